"""train.deploy_check --jax-from: an earlier check's JAX half is reused only for the same episodes and weights."""

import json

import pytest

from train import deploy_check as D


def test_jax_half_is_reused_only_for_the_same_episodes_and_weights(tmp_path):
    ck = tmp_path / "weights"
    ck.mkdir()
    (ck / "weights.npz").write_bytes(b"networks")
    (ck / "config.json").write_text("{}")

    def argv(out, steps="500"):
        return ["--agent", "tvenet", "--checkpoint", str(ck), "--steps", steps, "--out", str(out), "--no-png"]

    src = tmp_path / "first"
    (src / "jax").mkdir(parents=True)
    record = D._jax_record(argv(src / "jax"), ck)
    with pytest.raises(ValueError, match="no jax/deploy_check_jax.json"):
        D.reuse_jax_episodes(src, record)
    (src / "jax" / "deploy_check_jax.json").write_text(json.dumps(record))
    rows = [{"episode": 0, "coverage_m2": 12.5}]
    (src / "jax" / "metrics.json").write_text(json.dumps({"per_episode": rows}))

    assert D.reuse_jax_episodes(src, D._jax_record(argv(tmp_path / "second" / "jax"), ck)) == rows  # --out aside
    with pytest.raises(ValueError, match="other episodes.*500 -> 200"):
        D.reuse_jax_episodes(src, D._jax_record(argv(src / "jax", steps="200"), ck))
    (ck / "weights.npz").write_bytes(b"retrained")
    with pytest.raises(ValueError, match="other checkpoint files"):
        D.reuse_jax_episodes(src, D._jax_record(argv(src / "jax"), ck))
