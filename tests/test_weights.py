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
