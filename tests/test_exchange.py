"""train.exchange (Table 4's exchange study): one run's mapper side with another run's policies."""

import dataclasses

import jax
import numpy as np
import pytest
from train_tiny import tiny_config

from train import exchange as X
from tvenet_jax.agents.tvenet import Nets
from tvenet_jax.training.checkpoint import load_variables
from tvenet_jax.training.config import ConfigError
from tvenet_jax.training.weights import save_weights


def _args(mapper, policies, out):
    return ["--mapper", str(mapper), "--policies", str(policies), "--out", str(out)]


def _folder(path, cfg, seed):
    variables = jax.device_get(Nets(cfg.nets).init(jax.random.PRNGKey(seed)))
    save_weights(variables, cfg, path, dtype=np.float32)
    return variables


def test_exchange_takes_the_mapper_side_and_the_policies_from_their_runs(tmp_path):
    tfpm = tiny_config()
    nets = dataclasses.replace(tfpm.nets, mapper=dataclasses.replace(tfpm.nets.mapper, kind="resnet18"))
    res = dataclasses.replace(tfpm, nets=nets)
    va = _folder(tmp_path / "a", tfpm, 0)
    vb = _folder(tmp_path / "b", res, 1)
    assert X.main(_args(tmp_path / "b", tmp_path / "a", tmp_path / "x")) == 0
    cfg, got = load_variables(tmp_path / "x")
    assert cfg.nets.mapper.kind == "resnet18" and cfg.nets.local_policy == tfpm.nets.local_policy
    for side, src in [(X.MAPPER_SIDE, vb), (X.POLICY_SIDE, va)]:
        for key in side:
            for a, b in zip(jax.tree_util.tree_leaves(src[key]), jax.tree_util.tree_leaves(got[key]), strict=True):
                np.testing.assert_array_equal(a, b)  # float32: exact


def test_exchange_of_runs_whose_policies_see_other_inputs_is_a_clear_error(tmp_path, capsys):
    a = tiny_config()
    b = dataclasses.replace(a, maps=dataclasses.replace(a.maps, map_size=a.maps.map_size * 2))
    _folder(tmp_path / "a", a, 0)
    _folder(tmp_path / "b", b, 1)
    with pytest.raises(ConfigError, match="maps.map_size"):
        X.exchange(tmp_path / "a", tmp_path / "b")
    assert X.main(_args(tmp_path / "a", tmp_path / "b", tmp_path / "x")) == 2
    assert "maps.map_size" in capsys.readouterr().err and not (tmp_path / "x").exists()
