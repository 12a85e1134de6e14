"""Export: Flax -> torch -> ONNX parity per network (tiny configs), export_all bundle, clear conversion errors."""

import dataclasses
import json

import jax
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

from tvenet_jax.export import (  # noqa: E402
    build_torch,
    check_parity,
    export_all,
    export_onnx,
    flax_to_state_dict,
    load_torch,
)
from tvenet_jax.export.onnx_export import to_export_layout  # noqa: E402
from tvenet_jax.networks import NetworksConfig, make_networks  # noqa: E402

TINY = NetworksConfig.tiny()
NAMES = ["tfpm", "resnet18", "pose", "global_policy", "local_policy"]


def _randomised(variables: dict, seed: int) -> dict:
    """Perturb every leaf (biases, norm scales, BN running stats too) so parity exercises all of them.

    Multiplicative on kernels and scales so activations keep the scale of a trained network."""
    leaves, treedef = jax.tree_util.tree_flatten_with_path(variables)
    rng = np.random.default_rng(seed)
    out = []
    for path, leaf in leaves:
        a, name = np.asarray(leaf), getattr(path[-1], "key", "")
        if name == "kernel" and not a.any():  # zero-initialised output layers (the pose heads): give them weights
            out.append(0.1 * rng.standard_normal(a.shape).astype(np.float32))
        elif name in ("kernel", "embedding", "scale", "var"):
            out.append(a * rng.uniform(0.7, 1.3, a.shape).astype(np.float32))
        else:  # biases, BN running means
            out.append(a + 0.1 * rng.standard_normal(a.shape).astype(np.float32))
    return jax.tree_util.tree_unflatten(treedef, out)


@pytest.fixture(scope="module")
def tiny():
    torch.set_num_threads(2)
    nets = make_networks(TINY)
    out = {}
    for i, name in enumerate(NAMES):
        net = nets[name]
        out[name] = (net, _randomised(net.init(jax.random.key(i), *net.example_inputs(jax.random.key(0), 1)), i))
    return out


@pytest.mark.parametrize("name", NAMES)
def test_torch_and_onnx_match_flax(tiny, tmp_path, name):
    net, variables = tiny[name]
    module = load_torch(name, variables, TINY)
    ex = [torch.from_numpy(a) for a in to_export_layout(net.inputs, net.example_inputs(jax.random.key(1), 2))]
    path = export_onnx(module, ex, tmp_path / f"{name}.onnx", [s.name for s in net.inputs],
                       [s.name for s in net.outputs])
    report = check_parity(net, variables, net.example_inputs(jax.random.key(2), 3), module, path)  # batch 3
    assert report["ok"], report
    assert set(report["torch"]) == set(report["onnx"]) == {s.name for s in net.outputs}
    assert report["max_abs_err"] <= 1e-4


def test_global_policy_with_the_nearness_channel_matches_flax(tmp_path):
    gp = dataclasses.replace(TINY.global_policy, in_channels=5)
    cfg = dataclasses.replace(TINY, global_policy=gp)
    net = make_networks(cfg)["global_policy"]
    assert net.inputs[0].shape[-1] == 5
    variables = _randomised(net.init(jax.random.key(7), *net.example_inputs(jax.random.key(0), 1)), 7)
    module = load_torch("global_policy", variables, cfg)
    ex = [torch.from_numpy(a) for a in to_export_layout(net.inputs, net.example_inputs(jax.random.key(1), 2))]
    path = export_onnx(module, ex, tmp_path / "gp5.onnx", ["maps"], ["logits", "value"])
    report = check_parity(net, variables, net.example_inputs(jax.random.key(2), 3), module, path)
    assert report["ok"] and report["max_abs_err"] <= 1e-4, report


def test_export_all_writes_bundle(tiny, tmp_path):
    names = ["pose", "global_policy"]
    variables = {n: tiny[n][1] for n in names}
    net = tiny["pose"][0]
    examples = {"pose": net.example_inputs(jax.random.key(5), 2)}
    report = export_all(variables, TINY, tmp_path, example_inputs=examples)
    assert set(report) == set(names) and set(report["pose"]) == {"random", "examples"}
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["opset"] >= 17
    assert manifest["normalisation"]["mean"] == [0.485, 0.456, 0.406]
    assert {"jax", "flax", "torch", "onnx"} <= set(manifest["versions"])
    pose = manifest["networks"]["pose"]
    assert pose["inputs"][0] == {"name": "ego_map", "shape": ["B", 2, 32, 32], "dtype": "float32",
                                 "layout": "NCHW"}
    assert pose["config"]["map_size"] == 32
    gp = manifest["networks"]["global_policy"]
    assert gp["outputs"][0]["shape"] == ["B", 9] and gp["outputs"][1]["shape"] == ["B"]
    sd = torch.load(tmp_path / "pose.pt")
    module = build_torch("pose", TINY)
    module.load_state_dict(sd, strict=True)
    for n in names:
        assert (tmp_path / f"{n}.onnx").stat().st_size > 1000


def test_static_batch_export_has_fixed_shapes_and_keeps_parity(tiny, tmp_path):
    """`static_batch=1` (the robot's batch, what TensorRT engines without profiles need): every ONNX input and
    output shape is fixed, and the parity checks (batch 3 examples, run in chunks) still pass."""
    import onnxruntime as ort

    net = tiny["pose"][0]
    examples = {"pose": net.example_inputs(jax.random.key(6), 3)}
    report = export_all({"pose": tiny["pose"][1]}, TINY, tmp_path, example_inputs=examples, static_batch=1)
    assert report["pose"]["examples"]["ok"] and report["pose"]["examples"]["batch"] == 3
    sess = ort.InferenceSession(str(tmp_path / "pose.onnx"), providers=["CPUExecutionProvider"])
    for v in [*sess.get_inputs(), *sess.get_outputs()]:
        assert v.shape[0] == 1 and all(isinstance(d, int) for d in v.shape), (v.name, v.shape)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["onnx_batch"] == 1 and manifest["networks"]["pose"]["inputs"][0]["shape"][0] == 1
    with pytest.raises(ValueError, match="static_batch"):
        export_all({"pose": tiny["pose"][1]}, TINY, tmp_path, static_batch=-1)


def test_opset_13_export_writes_layer_norm_as_primitives_and_keeps_parity(tiny, tmp_path):
    """For TensorRT parsers older than opset 17: the TFPM (LayerNorm in every attention block) at opset 13."""
    import onnx

    report = export_all({"tfpm": tiny["tfpm"][1]}, TINY, tmp_path, static_batch=1, opset=13)
    assert report["tfpm"]["random"]["ok"], report
    model = onnx.load(tmp_path / "tfpm.onnx")
    assert model.opset_import[0].version == 13
    assert "LayerNormalization" not in {n.op_type for n in model.graph.node}
    assert json.loads((tmp_path / "manifest.json").read_text())["opset"] == 13
    with pytest.raises(ValueError, match="opset"):
        export_all({"pose": tiny["pose"][1]}, TINY, tmp_path, opset=11)


def test_state_dicts_in_the_runtime_mirrors_match_flax(tiny, tmp_path):
    """Export -> runtime from the `.pt` files: each state dict, loaded into the runtime's torch mirror built from the
    manifest's JSON config (plain `core.config` dataclasses, no Flax), gives the Flax outputs."""
    from tvenet_jax.core import config as core_config
    from tvenet_jax.deploy.engines import TorchEngine
    from tvenet_jax.deploy.torch_modules import load_state_dict_file

    classes = {"tfpm": core_config.TFPMConfig, "resnet18": core_config.ResNetMapperConfig,
               "pose": core_config.PoseConfig, "global_policy": core_config.GlobalPolicyConfig,
               "local_policy": core_config.LocalPolicyConfig}
    export_all({n: tiny[n][1] for n in NAMES}, TINY, tmp_path)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    for i, name in enumerate(NAMES):
        net, variables = tiny[name]
        entry = manifest["networks"][name]
        cfg = core_config.from_dict(classes[name], entry["config"])
        assert cfg == core_config.config_for(name, TINY)
        module = load_state_dict_file(name, cfg, tmp_path / entry["files"]["state_dict"])
        inputs = net.example_inputs(jax.random.key(10 + i), 2)
        report = check_parity(net, variables, inputs, module)
        assert report["ok"] and report["max_abs_err"] <= 1e-4, (name, report)
        engine = TorchEngine(module)  # what `Agent(engine="torch")` calls
        ex = to_export_layout(net.inputs, inputs)
        with torch.no_grad():
            ref = module(*map(torch.from_numpy, ex))
        for got, r in zip(engine(*ex), ref if isinstance(ref, tuple) else (ref,), strict=True):
            np.testing.assert_array_equal(got, r.numpy())


def test_export_all_raises_on_parity_failure(tiny, tmp_path):
    with pytest.raises(RuntimeError, match="parity above"):
        export_all({"pose": tiny["pose"][1]}, TINY, tmp_path, tol=0.0)


def test_state_dict_conventions(tiny):
    net, variables = tiny["local_policy"]
    sd = flax_to_state_dict("local_policy", variables, TINY)
    p = variables["params"]
    np.testing.assert_array_equal(sd["actor.weight"].numpy(), np.asarray(p["actor"]["kernel"]).T)
    k = np.asarray(p["encoder"]["trunk"]["conv1"]["kernel"])  # HWIO
    np.testing.assert_array_equal(sd["encoder.trunk.conv1.weight"].numpy(), k.transpose(3, 2, 0, 1))
    h = TINY.local_policy.hidden
    w_hh = sd["gru.weight_hh_l0"].numpy()
    np.testing.assert_array_equal(w_hh[h:2 * h], np.asarray(p["gru"]["hz"]["kernel"]).T)  # r, z, n order
    assert np.all(sd["gru.bias_hh_l0"].numpy()[:2 * h] == 0)
    _, tv = tiny["tfpm"]
    sd_t = flax_to_state_dict("tfpm", tv, TINY)
    dw = np.asarray(tv["params"]["encoder"]["stage1_block0"]["attn"]["sr"]["kernel"])  # [9, 9, 1, C]
    assert sd_t["encoder.stage1_block0.attn.sr.weight"].shape == (dw.shape[3], 1, 9, 9)
    np.testing.assert_array_equal(sd_t["encoder.norm1.bias"].numpy(), tv["params"]["encoder"]["norm1"]["bias"])
    np.testing.assert_array_equal(sd_t["encoder.stem.norm1.running_var"].numpy(),
                                  tv["batch_stats"]["encoder"]["stem"]["norm1"]["var"])


def test_wrong_shape_or_architecture_gives_clear_error(tiny):
    small = NetworksConfig.small()
    _, tv = tiny["tfpm"]
    with pytest.raises(ValueError, match=r"tfpm: parameter params/encoder/stem/conv1/kernel has shape "
                                         r"\(3, 3, 3, 8\), expected \(3, 3, 3, 16\)"):
        flax_to_state_dict("tfpm", tv, small)
    _, pv = tiny["pose"]
    missing = {"params": {k: v for k, v in pv["params"].items() if k != "head_y_fc2"}}
    with pytest.raises(ValueError, match=r"missing parameter params/head_y_fc2/kernel \(expected shape \(16, 1\)\)"):
        flax_to_state_dict("pose", missing, TINY)
    extra = {"params": {**pv["params"], "head_z_fc1": pv["params"]["head_x_fc1"]}}
    with pytest.raises(ValueError, match="unexpected parameters not in the architecture: params/head_z_fc1"):
        flax_to_state_dict("pose", extra, TINY)
    with pytest.raises(ValueError, match="no torch mirror for network 'aux'"):
        build_torch("aux", TINY)
