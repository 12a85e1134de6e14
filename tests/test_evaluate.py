"""`python -m train.evaluate` end to end with tiny settings, and its input errors."""

import csv
import json

import cv2
import numpy as np
import pytest

from train.evaluate import main

TINY = ["--split", "val", "--episodes", "2", "--steps", "30", "--every", "10", "--image-size", "32",
        "--map-size", "160", "--ego-size", "32", "--max-rooms", "1", "--max-area", "25", "--batch", "2"]


def test_cli_writes_metrics_curve_and_figures(tmp_path, capsys):
    out = tmp_path / "eval"
    assert main(["--agent", "frontier", "--out", str(out), *TINY]) == 0
    printed = capsys.readouterr().out
    assert "mean" in printed and "compile" in printed

    report = json.loads((out / "metrics.json").read_text())
    assert report["agent"] == "frontier" and report["steps"] == 30 and len(report["per_episode"]) == 2
    rows = report["per_episode"]
    assert [r["episode"] for r in rows] == [0, 1] and rows[0]["scene"] == "val_00000"
    for r in rows:
        for k in ("iou_mean", "iou_free", "iou_occ", "coverage_ratio"):
            assert 0.0 <= r[k] <= 1.0, (k, r[k])
        assert r["coverage_m2"] > 0.5 and r["acc_m2"] > 0.0
        assert r["iou_mean"] == pytest.approx((r["iou_free"] + r["iou_occ"]) / 2, abs=1e-6)
    assert report["mean"]["coverage_m2"] == pytest.approx(np.mean([r["coverage_m2"] for r in rows]))

    with open(out / "curve.csv") as f:
        curve = list(csv.DictReader(f))
    assert [int(c["step"]) for c in curve] == [10, 20, 30]
    cov = [float(c["coverage_m2"]) for c in curve]
    assert cov == sorted(cov) and cov[-1] == pytest.approx(report["mean"]["coverage_m2"], rel=1e-4)

    pngs = sorted((out / "episodes").glob("*.png"))
    assert [p.name for p in pngs] == ["ep000_val_00000.png", "ep001_val_00001.png"]
    img = cv2.imread(str(pngs[0]))
    assert img.shape == (28 + 256 + 20, 128 + 2 * 256, 3)
    # The ground-truth panel shows free floor (light) and the trajectory (red: high R, low G/B in BGR).
    gt = img[28:284, 128:384]
    assert np.any(np.all(gt == (245, 245, 245), axis=-1))
    assert np.any((gt[..., 2] > 180) & (gt[..., 1] < 90))
    assert (out / "scenes").is_dir()  # generated scenes are cached under --out


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--agent", "tvenet"], "python -m train.run"),
        (["--agent", "random", "--every", "7"], "--every 7 must divide --steps 30"),
        (["--agent", "random", "--scene", "/nonexistent/flat.xml"], "no such scene file"),
        (["--agent", "random", "--map-size", "64"], "--map-size"),
    ],
)
def test_cli_input_errors_are_clear(tmp_path, capsys, extra, message):
    argv = [*TINY, "--out", str(tmp_path / "e"), *extra]
    assert main(argv) == 2
    assert message in capsys.readouterr().err
