"""Shipped weights: a float16 .npz next to the config that load_variables reads like a checkpoint."""

import dataclasses

import jax
import numpy as np
import pytest
from train_tiny import tiny_config

from tvenet_jax.agents.tvenet import Nets
from tvenet_jax.training.checkpoint import ArchitectureMismatch, load_variables
from tvenet_jax.training.weights import save_weights


def test_weights_round_trip_and_mismatch_is_clear(tmp_path):
    cfg = tiny_config()
    variables = jax.device_get(Nets(cfg.nets).init(jax.random.PRNGKey(0)))
    save_weights(variables, cfg, tmp_path / "w", {"revision": "test"})
    cfg2, loaded = load_variables(tmp_path / "w")
    assert cfg2 == cfg
    flat_a, tree_a = jax.tree_util.tree_flatten(variables)
    flat_b, tree_b = jax.tree_util.tree_flatten(loaded)
    assert tree_a == tree_b
    for a, b in zip(flat_a, flat_b, strict=True):
        assert b.dtype == a.dtype
        np.testing.assert_allclose(b, a, rtol=1e-3, atol=1e-4)  # float16 storage
    # Weights of another architecture: a short error that names the file.
    other = dataclasses.replace(cfg.nets, pose=dataclasses.replace(cfg.nets.pose, hidden=32))
    save_weights(jax.device_get(Nets(other).init(jax.random.PRNGKey(1))), cfg, tmp_path / "bad")
    with pytest.raises(ArchitectureMismatch, match="weights.npz") as e:
        load_variables(tmp_path / "bad")
    assert len(str(e.value)) < 600


def test_every_shipped_weights_folder_loads_as_its_networks():
    """What a fresh clone ships under weights/ loads into the networks its config builds (what evaluate, export
    and --init-from read), with finite values and the parameter count its meta.json states."""
    import json
    from pathlib import Path

    folders = sorted(p.parent for p in (Path(__file__).parents[1] / "weights").glob("*/weights.npz"))
    assert folders, "no shipped weights under weights/"
    for folder in folders:
        cfg, variables = load_variables(folder)  # raises ArchitectureMismatch if the arrays do not fit
        shapes = jax.eval_shape(Nets(cfg.nets).init, jax.random.PRNGKey(0))
        assert jax.tree_util.tree_structure(shapes) == jax.tree_util.tree_structure(variables), folder
        leaves = jax.tree_util.tree_leaves(variables)
        assert [x.shape for x in jax.tree_util.tree_leaves(shapes)] == [np.shape(x) for x in leaves], folder
        assert all(np.isfinite(np.asarray(x, np.float32)).all() for x in leaves), folder
        meta = json.loads((folder / "meta.json").read_text())
        assert sum(int(np.size(x)) for x in leaves) >= meta["parameters"], folder


def test_shift_mapper_logit_moves_only_its_channel():
    from tvenet_jax.training.weights import shift_mapper_logit

    cfg = tiny_config()
    nets = Nets(cfg.nets)
    variables = {"mapper": jax.device_get(nets.mapper.init(jax.random.PRNGKey(0))), "pose": {"params": {}}}
    rgb = jax.random.uniform(jax.random.PRNGKey(1), (1, 32, 32, 3))
    before = nets.mapper.apply(variables["mapper"], rgb).logits
    shifted = shift_mapper_logit(variables, 1.25)
    after = nets.mapper.apply(shifted["mapper"], rgb).logits
    np.testing.assert_allclose(after[..., 0], before[..., 0] - 1.25, atol=1e-5)
    np.testing.assert_allclose(after[..., 1], before[..., 1], atol=1e-6)
    # the input is untouched and every other network's variables are the same objects
    assert nets.mapper.apply(variables["mapper"], rgb).logits[..., 0].max() == before[..., 0].max()
    assert all(shifted[k] is variables[k] for k in variables if k != "mapper")
    with pytest.raises(ValueError, match="head/conv2/bias"):
        shift_mapper_logit({"mapper": {"params": {}}}, 1.0)
    # the explored channel alike, the occupied one untouched
    explored = nets.mapper.apply(shift_mapper_logit(variables, -0.5, "explored")["mapper"], rgb).logits
    np.testing.assert_allclose(explored[..., 1], before[..., 1] + 0.5, atol=1e-5)
    np.testing.assert_allclose(explored[..., 0], before[..., 0], atol=1e-6)
    with pytest.raises(ValueError, match="'free': choose one of occupied, explored"):
        shift_mapper_logit(variables, 1.0, "free")
