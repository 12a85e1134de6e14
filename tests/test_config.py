"""Config presets, dotted overrides with clear errors, and the JSON round trip."""

import pytest

from train.run import load_config
from tvenet_jax.training import config as C


def test_presets_validate_and_round_trip(tmp_path):
    for name in ("default", "debug", "paper"):
        cfg = load_config(name, [])
        C.save_json(cfg, tmp_path / f"{name}.json")
        assert C.load_json(tmp_path / f"{name}.json") == cfg


def test_dotted_overrides():
    cfg = load_config("debug", ["ppo_local.lr=1e-4", "mapper.tmf.enabled=false", "maps.register_mode=avg"])
    assert cfg.ppo_local.lr == 1e-4 and cfg.mapper.tmf.enabled is False and cfg.maps.register_mode == "avg"


def test_typo_in_key_suggests_the_fix():
    with pytest.raises(C.ConfigError, match="did you mean ppo_local"):
        load_config("debug", ["ppo_locl.lr=1e-4"])
    with pytest.raises(C.ConfigError, match="expected a number"):
        load_config("debug", ["ppo_local.lr=fast"])
    with pytest.raises(C.ConfigError, match="is a section"):
        load_config("debug", ["ppo_local=1"])
    with pytest.raises(C.ConfigError, match="unknown preset"):
        load_config("nope", [])


def test_inconsistent_config_is_an_error():
    with pytest.raises(C.ConfigError, match="episode_steps"):
        load_config("debug", ["episode_steps=33"])
    with pytest.raises(C.ConfigError, match="ppo_local.minibatches"):
        load_config("debug", ["ppo_local.minibatches=3"])
