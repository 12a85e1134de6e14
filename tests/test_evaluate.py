"""`python -m train.evaluate` end to end with tiny settings, scene generation, and input errors."""

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from train.evaluate import main, pose_errors

SCENE = Path(__file__).resolve().parents[1] / "scenes" / "examples" / "two_rooms.xml"
# The settings of tests/test_baselines.py: in one session the CLI reuses its compiled random-agent rollout
# (compiling dominates the cost on a CPU; 160 steps of the random agent take a few seconds).
SMALL = ["--episodes", "2", "--batch", "2", "--steps", "160", "--every", "40", "--image-size", "32",
         "--map-size", "160", "--ego-size", "64"]
TINY_GEN = ["--split", "val", "--episodes", "2", "--steps", "30", "--every", "10", "--image-size", "32",
            "--map-size", "160", "--ego-size", "32", "--max-rooms", "1", "--max-area", "25"]


def test_cli_writes_metrics_curve_and_figures(tmp_path, capsys):
    out = tmp_path / "eval"
    assert main(["--agent", "random", "--scene", str(SCENE), "--out", str(out), *SMALL]) == 0
    printed = capsys.readouterr().out
    assert "mean" in printed and "compile" in printed

    report = json.loads((out / "metrics.json").read_text())
    assert report["agent"] == "random" and report["steps"] == 160 and report["split"] is None
    rows = report["per_episode"]
    assert [r["episode"] for r in rows] == [0, 1]
    for r in rows:
        for k in ("iou_mean", "iou_free", "iou_occ", "coverage_ratio"):
            assert 0.0 <= r[k] <= 1.0, (k, r[k])
        assert r["coverage_m2"] > 0.2 and r["acc_m2"] > 0.0
        assert r["coverage_m2"] < 26.0  # the two rooms' floor
        assert r["iou_mean"] == pytest.approx((r["iou_free"] + r["iou_occ"]) / 2, abs=1e-6)
        x, y, _ = r["start_pose"]
        assert -3.0 < x < 3.5 and -2.0 < y < 2.0
        assert 0.0 <= r["pose_err_m"] < 1.0 and 0.0 <= r["heading_err_deg"] <= 180.0  # odometry drift
    assert rows[0]["start_pose"] != rows[1]["start_pose"]  # different episode seeds
    assert report["mean"]["coverage_m2"] == pytest.approx(np.mean([r["coverage_m2"] for r in rows]))

    with open(out / "curve.csv") as f:
        curve = list(csv.DictReader(f))
    assert [int(c["step"]) for c in curve] == [40, 80, 120, 160]
    cov = [float(c["coverage_m2"]) for c in curve]
    assert cov == sorted(cov) and cov[-1] == pytest.approx(report["mean"]["coverage_m2"], rel=1e-4)

    pngs = sorted((out / "episodes").glob("*.png"))
    assert len(pngs) == 2 and pngs[0].name.startswith("ep000_")
    img = cv2.imread(str(pngs[0]))
    assert img.shape == (28 + 256 + 20, 128 + 2 * 256, 3)
    # The ground-truth panel shows free floor (light grey) and the trajectory (red: high R, low G in BGR).
    gt = img[28:284, 128:384]
    assert np.any(np.all(gt == (245, 245, 245), axis=-1))
    assert np.any((gt[..., 2] > 180) & (gt[..., 1] < 90))


def test_pose_errors_compare_the_estimate_with_the_truth_in_the_map_frame():
    # The map frame is centred on the apartment; headings wrap (3.1 and -3.1 rad are 4.8 degrees apart).
    err = pose_errors([0.1, 0.2, 3.1], [1.1, 2.2, -3.1], [1.0, 2.0])
    assert err["pose_err_m"] == pytest.approx(0.0, abs=1e-9)
    assert err["heading_err_deg"] == pytest.approx(np.degrees(2 * np.pi - 6.2))
    assert pose_errors([0.3, -0.4, 0.0], [0.0, 0.0, 0.5], [0.0, 0.0])["pose_err_m"] == pytest.approx(0.5)


def test_cli_generates_held_out_scenes_deterministically(tmp_path, capsys):
    # A learned agent without a checkpoint fails after the scenes are generated (no compile needed).
    for run in ("a", "b"):
        assert main(["--agent", "tvenet", "--out", str(tmp_path / run), *TINY_GEN]) == 2
        assert "python -m train.run" in capsys.readouterr().err
    xmls = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a" / "scenes").rglob("*.xml"))
    assert [p.name for p in xmls] == ["val_00000.xml", "val_00001.xml"]
    for p in xmls:
        assert (tmp_path / "a" / p).read_bytes() == (tmp_path / "b" / p).read_bytes()


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--every", "7"], "--every 7 must divide --steps 30"),
        (["--scene", "/nonexistent/flat.xml"], "no such scene file"),
        (["--map-size", "64"], "--map-size"),
        (["--scene", str(SCENE), "--scene-dir", "/tmp"], "either --scene or --scene-dir"),
        (["--decision-every", "5"], "agent 'random' has no learned policies"),
        (["--step-horizon", "100"], "agent 'random' has no learned policies"),
        (["--planner", "downsample=2"], "agent 'random' has no learned policies"),
        (["--planner", "downsampel=2"], "planner setting 'downsampel=2': use KEY=VALUE with KEY one of downsample"),
        (["--planner", "stg_timeout=soon"], "stg_timeout takes an int"),
        (["--step-horizon", "-1"], "step horizon -1: must be >= 0"),
    ],
)
def test_cli_input_errors_are_clear(tmp_path, capsys, extra, message):
    assert main(["--agent", "random", "--out", str(tmp_path / "e"), *TINY_GEN, *extra]) == 2
    assert message in capsys.readouterr().err
