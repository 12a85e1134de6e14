"""Networks: shapes, parameter counts, jit, GRU consistency, train/eval behaviour, init, helpers."""

import dataclasses
import math
import subprocess
import sys

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tvenet_jax.constants import NUM_SEMANTIC_CLASSES
from tvenet_jax.networks import (
    MapperConfig,
    NetworksConfig,
    ResT,
    ResTConfig,
    make_aux_model,
    make_mapper,
    make_networks,
    param_count,
    rest_lite,
    rest_reference_param_count,
    rest_small,
    transfer_encoder,
)
from tvenet_jax.networks.base import init_variables
from tvenet_jax.networks.layers import DepthwiseConv, OneHotEmbed, batch_norm, conv, max_pool, resize_bilinear
from tvenet_jax.networks.rest import REST_LITE_REPORTED_PARAMS, REST_SMALL_REPORTED_PARAMS

TINY = NetworksConfig.tiny()
KEY = jax.random.key(0)


def _abstract_params(module, *inputs):
    return jax.eval_shape(lambda: module.init(jax.random.key(0), *inputs))


# ------------------------------------------------------------------------------------- parameter counts
@pytest.mark.parametrize("cfg, reported", [(rest_lite(), REST_LITE_REPORTED_PARAMS),
                                           (rest_small(), REST_SMALL_REPORTED_PARAMS)])
def test_rest_param_count_matches_reference(cfg, reported):
    got = param_count(_abstract_params(ResT(cfg), jnp.zeros((1, 64, 64, 3))))
    expected = rest_reference_param_count(cfg)
    assert got == expected
    # The published count includes the 512 -> 1000 classifier that the extractor drops.
    with_head = rest_reference_param_count(cfg, num_classes=1000)
    assert abs(with_head - reported) / reported < 0.01
    classifier = 512 * 1000 + 1000
    assert abs(got - (reported - classifier)) / (reported - classifier) < 0.01


def test_rest_lite_is_about_ten_million():
    got = param_count(_abstract_params(ResT(rest_lite()), jnp.zeros((1, 64, 64, 3))))
    assert 9.9e6 < got < 10.1e6


# --------------------------------------------------------------------------------------------- shapes
def _expected_shapes(cfg: NetworksConfig, b: int) -> dict:
    v, g, h = cfg.mapper.map_size, cfg.global_policy.grid, cfg.local_policy.hidden
    return {"tfpm": [(b, v, v, 2), (b, v, v, 2)], "resnet18": [(b, v, v, 2), (b, v, v, 2)],
            "pose": [(b, 3)], "global_policy": [(b, g * g), (b,)], "local_policy": [(b, 4), (b,), (b, h)]}


def test_paper_output_shapes():
    cfg, b = NetworksConfig(), 2
    want = _expected_shapes(cfg, b)
    for name, net in make_networks(cfg).items():
        x = net.example_inputs(KEY, b)
        variables = jax.eval_shape(lambda net=net, x=x: net.module.init(KEY, *x))
        out = jax.eval_shape(lambda v, net=net, x=x: net.apply(v, *x), variables)
        got = [o.shape for o in jax.tree_util.tree_leaves(out)]
        assert got == want[name], name


def test_paper_defaults():
    cfg = NetworksConfig()
    assert cfg.mapper.image_size == 128 and cfg.mapper.map_size == 64
    assert cfg.global_policy.map_size == 240 and cfg.global_policy.grid == 30
    assert cfg.local_policy.hidden == 256 and cfg.local_policy.embed_dim == 32
    assert cfg.local_policy.feature_dim == 256


def test_aux_shapes_and_encoder_transfer():
    for kind in ("tfpm", "resnet18"):
        mcfg = MapperConfig(kind=kind, tfpm=TINY.mapper.tfpm, resnet18=TINY.mapper.resnet18)
        aux, mapper = make_aux_model(mcfg, TINY.aux), make_mapper(mcfg)
        x = aux.example_inputs(KEY, 2)
        va, vm = aux.init(jax.random.key(1), *x), mapper.init(jax.random.key(2), *x)
        out = jax.eval_shape(lambda v, x=x, aux=aux: aux.apply(v, *x), va)
        assert out.cls_logits.shape == (2, NUM_SEMANTIC_CLASSES)
        assert out.seg_logits.shape == (2, 64, 64, NUM_SEMANTIC_CLASSES)
        moved = transfer_encoder(va, vm)
        for col in moved:
            same = jax.tree_util.tree_map(np.array_equal, moved[col]["encoder"], va[col]["encoder"])
            assert all(jax.tree_util.tree_leaves(same)), (kind, col)
            assert np.array_equal(moved["params"]["head"]["conv2"]["kernel"], vm["params"]["head"]["conv2"]["kernel"])
        # bare params trees work too
        moved_p = transfer_encoder(va["params"], vm["params"])
        same = jax.tree_util.tree_map(np.array_equal, moved_p["encoder"], va["params"]["encoder"])
        assert all(jax.tree_util.tree_leaves(same))


def test_transfer_encoder_rejects_other_architecture():
    def abstract(net):
        return jax.eval_shape(lambda: net.module.init(KEY, *net.example_inputs(KEY, 1)))

    vm = abstract(make_mapper(TINY.mapper))
    wider = dataclasses.replace(TINY.mapper.tfpm, extractor=ResTConfig(dims=(32, 64, 128, 256), depths=(1, 1, 1, 1)))
    with pytest.raises(ValueError, match=r"transfer_encoder: params/encoder/\S+ has shape \([^)]*\) in the aux "
                                         r"model, expected \([^)]*\)"):
        transfer_encoder(abstract(make_aux_model(wider)), vm)
    deeper = NetworksConfig.small().mapper
    with pytest.raises(ValueError, match=r"params/encoder keys differ: missing \[\], unexpected \['stage1_block1'"):
        transfer_encoder(abstract(make_aux_model(deeper)), vm)


# ------------------------------------------------------------------------------------- jit and values
@pytest.fixture(scope="module")
def tiny_vars():
    nets = make_networks(TINY)
    return {name: (net, net.init(jax.random.key(i), *net.example_inputs(KEY, 2)))
            for i, (name, net) in enumerate(nets.items())}


@pytest.fixture(scope="module")
def jitted(tiny_vars):
    """One jitted apply per tiny network (tests share compilations by using batch 3)."""
    return {name: jax.jit(net.apply, static_argnames="train") for name, (net, _) in tiny_vars.items()}


def test_jit_all_networks(tiny_vars, jitted):
    want = _expected_shapes(TINY, 3)
    for name, (net, variables) in tiny_vars.items():
        x = net.example_inputs(jax.random.key(7), 3)
        out = jitted[name](variables, *x)
        leaves = jax.tree_util.tree_leaves(out)
        assert [o.shape for o in leaves] == want[name], name
        assert all(bool(jnp.all(jnp.isfinite(o))) for o in leaves), name
        if name in ("tfpm", "resnet18"):
            np.testing.assert_allclose(out.probs, jax.nn.sigmoid(out.logits), atol=1e-6)
            # different images give different maps (the network looks at its input)
            assert float(jnp.abs(out.logits[0] - out.logits[1]).max()) > 1e-4


def test_mappers_interchangeable(tiny_vars):
    outs = {}
    for name in ("tfpm", "resnet18"):
        net, variables = tiny_vars[name]
        assert net.inputs == tiny_vars["tfpm"][0].inputs and net.outputs == tiny_vars["tfpm"][0].outputs
        x = net.example_inputs(KEY, 2)
        outs[name] = jax.eval_shape(lambda v, net=net, x=x: net.apply(v, *x), variables)
    assert type(outs["tfpm"]) is type(outs["resnet18"])
    assert outs["tfpm"].logits.shape == outs["resnet18"].logits.shape == (2, 32, 32, 2)
    assert make_mapper(MapperConfig(kind="resnet18")).name == "resnet18"
    with pytest.raises(ValueError, match="MapperConfig.kind"):
        MapperConfig(kind="vit")


def test_global_policy_goal_grid_resize():
    cfg = TINY.global_policy
    assert cfg.grid == 3  # G = 32 -> 4 cells after three stride-2 convs, resized to 3
    assert NetworksConfig.small().global_policy.grid == 8


# ---------------------------------------------------------------------------------------- GRU checks
def _np_gru(p, h, x):
    sig = lambda z: 1.0 / (1.0 + np.exp(-z))  # noqa: E731
    d = lambda n, v: v @ np.asarray(p[n]["kernel"]) + (np.asarray(p[n]["bias"]) if "bias" in p[n] else 0)  # noqa: E731
    r = sig(d("ir", x) + d("hr", h))
    z = sig(d("iz", x) + d("hz", h))
    n = np.tanh(d("in", x) + r * d("hn", h))
    return (1 - z) * n + z * h


def test_gru_step_matches_equations_and_scan(tiny_vars):
    net, variables = tiny_vars["local_policy"]
    T, B = 4, 2
    rng = np.random.default_rng(3)
    s = TINY.local_policy.image_size
    rgb = jnp.asarray(rng.uniform(size=(T, B, s, s, 3)), jnp.float32)
    rho = jnp.asarray(rng.uniform(0.1, 4.0, (T, B)), jnp.float32)
    phi = jnp.asarray(rng.uniform(-3.0, 3.0, (T, B)), jnp.float32)
    t = jnp.asarray(np.tile(np.arange(T)[:, None] * 40, (1, B)), jnp.int32)
    reset = jnp.asarray(np.zeros((T, B), bool)).at[2, 1].set(True)
    h0 = jnp.asarray(rng.normal(size=(B, TINY.local_policy.hidden)), jnp.float32)

    logits_s, value_s, h_s = jax.jit(net.apply_sequence)(variables, rgb, rho, phi, t, h0, reset)
    flat = [a.reshape(T * B, *a.shape[2:]) for a in (rgb, rho, phi, t)]
    feats = jax.jit(lambda v, *a: net.apply(v, *a, method="features"))(variables, *flat).reshape(T, B, -1)
    core = jax.jit(lambda v, x, h: net.apply(v, x, h, method="core"))
    h = h0
    gp = variables["params"]["gru"]
    for i in range(T):
        h = jnp.where(reset[i][:, None], 0.0, h)
        h_ref = _np_gru(gp, np.asarray(h), np.asarray(feats[i]))
        logits, value, h = core(variables, feats[i], h)
        np.testing.assert_allclose(h, h_ref, atol=1e-5)
        np.testing.assert_allclose(logits_s[i], logits, atol=1e-5)
        np.testing.assert_allclose(value_s[i], value, atol=1e-5)
    np.testing.assert_allclose(h_s, h, atol=1e-5)
    assert float(jnp.abs(h_s - h0).max()) > 1e-3
    assert net.initial_carry(5).shape == (5, TINY.local_policy.hidden)


def test_bucket_indices():
    cfg = NetworksConfig().local_policy
    rho = cfg.rho_buckets.index(jnp.array([0.0, 0.0625, 0.25, 1.0, 3.99, 100.0]))
    assert rho.tolist() == [0, 0, 2, 4, 5, 5]  # log2-spaced: 6 * (log2 x + 4) / 6
    phi = cfg.phi_buckets.index(jnp.array([-math.pi, -0.01, 0.0, 0.09, math.pi]))
    assert phi.tolist() == [0, 35, 36, 37, 71]
    t = cfg.t_buckets.index(jnp.array([0, 33, 34, 999, 5000]))
    assert t.tolist() == [0, 0, 1, 29, 29]


# -------------------------------------------------------------------------- train vs eval behaviour
def test_dropout_train_vs_eval(tiny_vars, jitted):
    net, variables = tiny_vars["pose"]
    # The heads start at zero (no correction); give them weights so dropout shows in the output.
    variables = jax.tree_util.tree_map_with_path(
        lambda p, v: v + 0.1 if "fc2" in jax.tree_util.keystr(p) and "kernel" in jax.tree_util.keystr(p) else v,
        variables,
    )
    x = net.example_inputs(jax.random.key(4), 3)
    f = jitted["pose"]
    e1, e2 = f(variables, *x), f(variables, *x)
    np.testing.assert_array_equal(e1, e2)
    t1, upd = f(variables, *x, train=True, rngs={"dropout": jax.random.key(1)})
    t1b, _ = f(variables, *x, train=True, rngs={"dropout": jax.random.key(1)})
    t2, _ = f(variables, *x, train=True, rngs={"dropout": jax.random.key(2)})
    assert upd == {}
    np.testing.assert_array_equal(t1, t1b)
    assert float(jnp.abs(t1 - t2).max()) > 1e-6 and float(jnp.abs(t1 - e1).max()) > 1e-6
    with pytest.raises(ValueError, match="rngs"):
        net.apply(variables, *x, train=True)


def test_batchnorm_momentum_and_stats():
    bn = batch_norm(train=True)
    x = np.random.default_rng(0).normal(size=(64, 4, 4, 3)) * [1.0, 2.0, 3.0] + [5.0, -1.0, 0.5]
    x = jnp.asarray(x, jnp.float32)
    v = {"params": {"scale": jnp.ones(3), "bias": jnp.zeros(3)},
         "batch_stats": {"mean": jnp.zeros(3), "var": jnp.ones(3)}}
    y, upd = jax.jit(lambda v, x: bn.apply(v, x, mutable=["batch_stats"]))(v, x)
    mean, var = np.asarray(x).mean(axis=(0, 1, 2)), np.asarray(x).var(axis=(0, 1, 2))
    np.testing.assert_allclose(upd["batch_stats"]["mean"], 0.1 * mean, rtol=1e-5)  # PyTorch momentum 0.1
    np.testing.assert_allclose(upd["batch_stats"]["var"], 0.9 + 0.1 * var, rtol=1e-5)
    y = np.asarray(y)
    np.testing.assert_allclose(y.mean(axis=(0, 1, 2)), 0.0, atol=1e-4)
    np.testing.assert_allclose(y.var(axis=(0, 1, 2)), var / (var + 1e-5), rtol=1e-4)
    # eval mode uses the running averages: with mean 0, var 1 the layer is the identity (up to eps)
    y_eval = jax.jit(batch_norm(train=False).apply)(v, x)
    np.testing.assert_allclose(y_eval, x / np.sqrt(1 + 1e-5), rtol=1e-5)


def test_mapper_train_mode_updates_batch_stats(tiny_vars, jitted):
    net, variables = tiny_vars["resnet18"]
    x = net.example_inputs(jax.random.key(5), 3)
    f = jitted["resnet18"]
    out_train, upd = f(variables, *x, train=True)
    out_eval = f(variables, *x)
    assert set(upd) == {"batch_stats"}
    old = variables["batch_stats"]["encoder"]["norm1"]["mean"]
    new = upd["batch_stats"]["encoder"]["norm1"]["mean"]
    assert float(jnp.abs(new - old).max()) > 1e-4
    assert float(jnp.abs(out_train.logits - out_eval.logits).max()) > 1e-4
    out_eval2 = f({**variables, **upd}, *x)
    assert float(jnp.abs(out_eval2.logits - out_eval.logits).max()) > 1e-6


def test_group_norm_policy_has_no_state(tiny_vars):
    net, variables = tiny_vars["local_policy"]
    assert set(variables) == {"params"}  # GroupNorm: nothing to update in train mode
    x = net.example_inputs(jax.random.key(6), 2)
    out, upd = jax.eval_shape(lambda v: net.apply(v, *x, train=True), variables)
    assert upd == {} and out[2].shape == (2, TINY.local_policy.hidden)


# --------------------------------------------------------------------------------------- layers, init
def test_resize_bilinear_half_pixel_known_values():
    x = jnp.array([0.0, 1.0, 2.0, 3.0]).reshape(1, 4, 1, 1)
    up = resize_bilinear(x, (8, 1))[0, :, 0, 0]
    np.testing.assert_allclose(up, [0, 0.25, 0.75, 1.25, 1.75, 2.25, 2.75, 3.0], atol=1e-6)
    down = resize_bilinear(x, (2, 1))[0, :, 0, 0]
    np.testing.assert_allclose(down, [0.5, 2.5], atol=1e-6)
    np.testing.assert_array_equal(resize_bilinear(x, (4, 1)), x)


@pytest.mark.parametrize("k, s, p, n", [(9, 8, 4, 12), (5, 4, 2, 10), (3, 1, 1, 5)])
def test_depthwise_conv_matches_grouped_conv(k, s, p, n):
    rng = np.random.default_rng(k * 10 + s)
    x = jnp.asarray(rng.normal(size=(2, n, n + 3, 5)), jnp.float32)
    m = DepthwiseConv(k, s, p)
    v = {"params": {"kernel": jnp.asarray(rng.normal(size=(k, k, 1, 5)), jnp.float32),
                    "bias": jnp.asarray(rng.normal(size=(5,)), jnp.float32)}}
    ref = jax.jit(conv(5, k, s, p, groups=5).apply)(v, x)
    np.testing.assert_allclose(jax.jit(m.apply)(v, x), ref, atol=1e-5)


def test_init_variables_distributions():
    from tvenet_jax.networks import make_local_policy

    lp = make_local_policy(NetworksConfig.small().local_policy)
    v = lp.init(jax.random.key(3))["params"]
    k = np.asarray(v["encoder"]["trunk"]["layer4_1"]["conv2"]["kernel"])  # 3 x 3 x 256 -> 256
    fan_in = 9 * 256
    assert abs(k.std() * math.sqrt(fan_in) - 1.0) < 0.02
    assert np.abs(k).max() <= 2.0 / 0.87962566 / math.sqrt(fan_in) + 1e-6
    assert abs(k.mean()) < 1e-3
    hr = np.asarray(v["gru"]["hr"]["kernel"])
    np.testing.assert_allclose(hr.T @ hr, np.eye(hr.shape[0]), atol=1e-4)
    emb = np.asarray(v["phi_embed"]["embedding"])
    assert abs(emb.std() * math.sqrt(emb.shape[1]) - 1.0) < 0.1
    assert np.all(np.asarray(v["gru"]["ir"]["bias"]) == 0)
    v2 = lp.init(jax.random.key(4))["params"]
    assert not np.array_equal(v2["actor"]["kernel"], v["actor"]["kernel"])
    # traced keys (jit / vmap over seeds) take the JAX path with the same tree
    net_p = make_networks(TINY)["pose"]
    x = net_p.example_inputs(KEY, 1)
    vj = jax.jit(net_p.init)(jax.random.key(1), *x)
    vn = net_p.init(jax.random.key(1), *x)
    assert jax.tree_util.tree_structure(vj) == jax.tree_util.tree_structure(vn)
    kj = np.asarray(vj["params"]["fc"]["kernel"])
    assert abs(kj.std() * math.sqrt(kj.shape[0]) - 1.0) < 0.1


def test_init_rejects_unknown_parameter_kind():
    import flax.linen as nn

    class Odd(nn.Module):
        @nn.compact
        def __call__(self, x, train=False):
            return x * self.param("gain", nn.initializers.ones, (3,))

    with pytest.raises(ValueError, match="no initialiser rule for params/gain"):
        init_variables(Odd(), KEY, jnp.ones((1, 3)))


# ------------------------------------------------------------------------------------ input checking
def test_bad_inputs_and_configs_give_clear_errors(tiny_vars):
    net, variables = tiny_vars["tfpm"]
    with pytest.raises(ValueError, match=r"input 'rgb' must have shape \[B, 64, 64, 3\].*got \[2, 32, 32, 3\]"):
        net.apply(variables, jnp.zeros((2, 32, 32, 3)))
    pose, pv = tiny_vars["pose"]
    with pytest.raises(ValueError, match="prev_ego_map_warped"):
        pose.apply(pv, jnp.zeros((1, 32, 32, 2)), jnp.zeros((1, 32, 32, 3)))
    with pytest.raises(ValueError, match=r"ResTConfig.dims\[1\]=30 must be divisible by heads\[1\]=4"):
        ResTConfig(dims=(32, 30, 64, 128), heads=(1, 4, 4, 8))
    with pytest.raises(ValueError, match="pose.map_size"):
        NetworksConfig(pose=NetworksConfig.small().pose)


def test_library_does_not_import_torch():
    code = ("import sys, tvenet_jax.networks, tvenet_jax.bench.models; "
            "sys.exit(1 if 'torch' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code], timeout=120).returncode == 0


def test_widened_global_policy_is_the_same_policy_until_trained():
    """`add_view_channel` (--init-from a 4-channel checkpoint into the 5-channel view): zero weights on the new
    channel, so logits and value ignore it and equal the old policy's on the first four."""
    from tvenet_jax.networks import make_global_policy
    from tvenet_jax.networks.global_policy import add_view_channel

    gp4 = TINY.global_policy
    net4, net5 = make_global_policy(gp4), make_global_policy(dataclasses.replace(gp4, in_channels=5))
    x = jax.random.uniform(jax.random.key(0), (2, gp4.map_size, gp4.map_size, 5))
    v4 = net4.init(jax.random.key(1), x[..., :4])
    v4 = jax.tree_util.tree_map(lambda a: a + 0.05 * jax.random.normal(jax.random.key(2), a.shape), v4)  # nonzero
    v5 = add_view_channel(v4)
    ref, got = net4.apply(v4, x[..., :4]), net5.apply(v5, x)
    np.testing.assert_allclose(got[0], ref[0], atol=1e-6)
    np.testing.assert_allclose(got[1], ref[1], atol=1e-6)
    with pytest.raises(ValueError, match="expected 4"):
        add_view_channel(v5)


@pytest.mark.parametrize("shape,ties", [((2, 9, 10, 3), False), ((2, 8, 8, 4), True), ((1, 17, 16, 2), True)])
@pytest.mark.parametrize("dtype", [jnp.float32, jnp.bfloat16])
def test_max_pool_has_nn_max_pools_values_and_gradient(shape, ties, dtype):
    x = jax.random.normal(jax.random.PRNGKey(0), shape)
    x = jax.nn.relu(jnp.round(x) if ties else x).astype(dtype)  # ties: whole windows of zeros and of equal values
    ref = lambda v: nn.max_pool(v, (3, 3), (2, 2), ((1, 1), (1, 1)))  # noqa: E731
    y, vjp_ref = jax.vjp(ref, x)
    y_new, vjp_new = jax.vjp(max_pool, x)
    assert y_new.shape == y.shape and bool((y_new == y).all())
    g = jax.random.normal(jax.random.PRNGKey(1), y.shape).astype(dtype)
    d_ref, d_new = (np.asarray(f(g)[0], np.float32) for f in (vjp_ref, vjp_new))
    # the same input gets each cotangent (the first maximum of a window, row-major); only the order in which
    # overlapping windows' cotangents add differs
    np.testing.assert_allclose(d_new, d_ref, rtol=0, atol=1e-6 if dtype == jnp.float32 else 2e-2)
    assert ((d_new != 0) == (d_ref != 0)).mean() > 0.999


def test_one_hot_embed_is_nn_embed():
    idx = jnp.array([[0, 3, 3], [5, 0, 5]])
    old, new = nn.Embed(6, 4), OneHotEmbed(6, 4)
    v_old, v_new = old.init(jax.random.PRNGKey(0), idx), new.init(jax.random.PRNGKey(0), idx)
    assert jax.tree.map(jnp.shape, v_old) == jax.tree.map(jnp.shape, v_new) == {"params": {"embedding": (6, 4)}}
    np.testing.assert_array_equal(v_new["params"]["embedding"], v_old["params"]["embedding"])  # same initialiser
    table = {"params": {"embedding": jax.random.normal(jax.random.PRNGKey(2), (6, 4)) * 1e3}}
    np.testing.assert_array_equal(new.apply(table, idx), old.apply(table, idx))  # exact, large values too
    w = jax.random.normal(jax.random.PRNGKey(3), (2, 3, 4))
    grads = [jax.grad(lambda t, m=m: (m.apply(t, idx) * w).sum())(table) for m in (old, new)]
    np.testing.assert_allclose(grads[1]["params"]["embedding"], grads[0]["params"]["embedding"], atol=1e-6)
