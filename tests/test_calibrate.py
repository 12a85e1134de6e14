"""`python -m train.calibrate`: tries occupied-logit shifts on val episodes and writes the winner as weights."""

import json
from pathlib import Path

import jax
import numpy as np
import pytest
from train_tiny import tiny_config

from train.calibrate import choose, main, parse_shifts
from tvenet_jax.agents.base import MapConfig
from tvenet_jax.agents.tvenet import Nets
from tvenet_jax.training.checkpoint import load_variables
from tvenet_jax.training.weights import save_weights

SCENE = Path(__file__).resolve().parents[1] / "scenes" / "examples" / "two_rooms.xml"
BIAS = ("mapper", "params", "head", "conv2", "bias")


def _bias(variables):
    for k in BIAS:
        variables = variables[k]
    return np.asarray(variables, np.float32)


def test_parse_and_choose():
    assert parse_shifts("0, 0.5,1") == [0.0, 0.5, 1.0]
    for bad in ("", "a,1", "1,1", "nan"):
        with pytest.raises(ValueError, match="--shifts"):
            parse_shifts(bad)
    table = {0.0: {"mean": {"m": 0.3}}, 1.0: {"mean": {"m": 0.5}}, 2.0: {"mean": {"m": 0.5}}}
    assert choose(table, "m") == 1.0  # ties go to the smaller shift


def test_cli_writes_the_chosen_shift_into_loadable_weights(tmp_path, capsys):
    cfg = tiny_config(maps=MapConfig(map_size=160, ego_size=24))
    variables = jax.device_get(Nets(cfg.nets).init(jax.random.PRNGKey(0)))
    save_weights(variables, cfg, tmp_path / "w", {"source": "test"})
    out = tmp_path / "cal"
    argv = ["--checkpoint", str(tmp_path / "w"), "--out", str(out), "--shifts", "0,4", "--episodes", "2",
            "--steps", "10", "--scene", str(SCENE)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "<- chosen" in printed

    record = json.loads((out / "calibration.json").read_text())
    table = record["shifts"]
    assert set(table) == {"0", "4"} and record["split"] == "val" and record["episodes"] == 2
    best = record["occupied_logit_shift"]
    assert table[f"{best:g}"]["mean"]["layout_iou_mean"] == max(t["mean"]["layout_iou_mean"] for t in table.values())
    assert table["0"]["paired_vs_first"]["mean"] == 0.0
    rows = table["4"]["per_episode"]  # every episode's scores, for paired comparisons with other weights
    assert rows["episode"] == [0, 1] and len(rows["layout_iou_mean"]) == 2
    assert np.mean(rows["layout_iou_mean"]) == pytest.approx(table["4"]["mean"]["layout_iou_mean"])
    # the winner is folded into the mapper's head bias; everything else is unchanged
    cfg2, cal = load_variables(out)
    assert cfg2 == cfg
    _, orig = load_variables(tmp_path / "w")
    np.testing.assert_allclose(_bias(cal), _bias(orig) - np.array([best, 0.0]), atol=1e-2)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["source"] == "test" and meta["calibration"]["occupied_logit_shift_total"] == best

    assert main(["--checkpoint", str(tmp_path / "w"), "--out", str(tmp_path / "w")]) == 2
    assert "is the --checkpoint folder" in capsys.readouterr().err
