"""Learning curves: curves.png from metrics.jsonl (+ eval.json), drawn where the values are."""

import json

import cv2
import numpy as np

from tvenet_jax.training.curves import COLOURS, PANEL_H, PANEL_W, main, read_metrics, series


def _write_run(tmp_path, with_eval: bool):
    rows = [{"step": 800 * (i + 1), "mapper/bce": 0.6 - 0.1 * i, "coverage_m2": 5.0 + i, "local_reward": -0.3,
             "global_return": 0.1 * i, "pose_err_est": 0.012, "pose_err_odom": 0.013} for i in range(4)]
    lines = [json.dumps(r) for r in rows]
    lines.insert(2, '{"step": 99, "mapper/bce": nu')  # a line cut by a kill
    (tmp_path / "metrics.jsonl").write_text("\n".join(lines) + "\n")
    if with_eval:
        (tmp_path / "eval.json").write_text(json.dumps({
            "curve_steps": [25, 50], "curve_iou_mean": {"tvenet (trained)": [0.1, 0.2], "untrained": [0.0, 0.05]}}))
    return rows


def test_curves_png_draws_each_series_and_skips_damaged_lines(tmp_path):
    _write_run(tmp_path, with_eval=False)
    rows = read_metrics(tmp_path / "metrics.jsonl")
    assert [r["step"] for r in rows] == [800, 1600, 2400, 3200]
    x, y = series(rows, "mapper/bce")
    np.testing.assert_allclose(y, [0.6, 0.5, 0.4, 0.3])
    assert main([str(tmp_path)]) == 0
    img = cv2.imread(str(tmp_path / "curves.png"))
    assert img.shape == (2 * PANEL_H, 3 * PANEL_W, 3)
    bce = img[:PANEL_H, :PANEL_W]
    ys, xs = np.nonzero(np.all(bce == COLOURS[0], axis=-1))
    assert len(xs) > 100  # the falling BCE line: its left end is higher (smaller row) than its right end
    assert ys[xs < xs.min() + 10].mean() < ys[xs > xs.max() - 10].mean()
    held_out = img[PANEL_H:, 2 * PANEL_W:]
    assert not np.all(held_out == COLOURS[0], axis=-1).any()  # no eval.json: nothing drawn


def test_curves_png_has_the_held_out_iou_of_eval_json(tmp_path, capsys):
    _write_run(tmp_path, with_eval=True)
    assert main([str(tmp_path), "--out", str(tmp_path / "c.png")]) == 0
    held_out = cv2.imread(str(tmp_path / "c.png"))[PANEL_H:, 2 * PANEL_W:]
    for colour in COLOURS[:2]:  # trained and untrained
        assert np.all(held_out == colour, axis=-1).sum() > 50
    assert main([str(tmp_path / "missing")]) == 2
    assert "metrics.jsonl: not found" in capsys.readouterr().err


def _write_eval(folder, agent, iou):
    folder.mkdir()
    rows = ["step,iou_mean,iou_free,iou_occ,acc_m2,coverage_m2,coverage_ratio"]
    rows += [f"{25 * (i + 1)},{v},{v},{v / 2},1.0,{2.0 * i},0.1" for i, v in enumerate(iou)]
    (folder / "curve.csv").write_text("\n".join(rows) + "\n")
    (folder / "metrics.json").write_text(json.dumps({"agent": agent}))


def test_eval_curves_compare_agents_over_the_episode(tmp_path, capsys):
    _write_eval(tmp_path / "a", "tvenet", [0.1, 0.3, 0.5])  # rising
    _write_eval(tmp_path / "b", "frontier", [0.4, 0.4, 0.4])  # flat
    out = tmp_path / "cmp.png"
    assert main(["--evals", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(out)]) == 0
    img = cv2.imread(str(out))
    assert img.shape == (PANEL_H, 3 * PANEL_W, 3)
    iou = img[:, :PANEL_W]
    ys, xs = np.nonzero(np.all(iou == COLOURS[0], axis=-1))
    assert ys[xs < xs.min() + 10].mean() > ys[xs > xs.max() - 10].mean()  # tvenet's line rises left to right
    ys, xs = np.nonzero(np.all(iou == COLOURS[1], axis=-1))
    on_line = np.abs(ys - np.median(ys)) <= 3  # the rest is its legend's text
    assert len(xs) > 50 and on_line.mean() > 0.8 and np.ptp(xs[on_line]) > PANEL_W // 2  # frontier's is flat
    assert main(["--evals", str(tmp_path / "nope"), "--out", str(out)]) == 2
    assert "curve.csv: not found" in capsys.readouterr().err


def test_legend_goes_to_the_corner_the_lines_leave_free():
    from tvenet_jax.training.curves import _legend_corner

    box = (40, 28, 400, 200)
    high_right = [np.array([[40, 150], [400, 40]])]  # a rising line: the top right is taken
    assert _legend_corner(high_right, 2, box) == (48, 32)  # top left
    assert _legend_corner([np.array([[40, 190], [400, 190]])], 2, box) == (290, 32)  # flat low line: top right


def _write_training_run(folder, bce):
    folder.mkdir()
    rows = [{"step": 51200 * (i + 1), "mapper/bce": b, "coverage_m2": 10.0 + i} for i, b in enumerate(bce)]
    (folder / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")


def test_run_comparison_overlays_runs_and_smooths(tmp_path, capsys):
    from tvenet_jax.training.curves import trailing_mean

    np.testing.assert_allclose(trailing_mean(np.array([1.0, 3.0, 5.0, 7.0]), 2), [1.0, 2.0, 4.0, 6.0])
    _write_training_run(tmp_path / "tfpm", [0.5, 0.45, 0.4, 0.35, 0.3])  # falling
    _write_training_run(tmp_path / "none", [0.6, 0.6, 0.6, 0.6, 0.6])  # flat
    out = tmp_path / "cmp.png"
    assert main(["--runs", str(tmp_path / "tfpm"), str(tmp_path / "none"), "--smooth", "2", "--out", str(out)]) == 0
    img = cv2.imread(str(out))
    assert img.shape == (PANEL_H, 4 * PANEL_W, 3)
    bce = img[:, :PANEL_W]
    ys, xs = np.nonzero(np.all(bce == COLOURS[0], axis=-1))
    assert ys[xs < xs.min() + 10].mean() < ys[xs > xs.max() - 10].mean()  # the first run's BCE falls (y grows down)
    ys, xs = np.nonzero(np.all(bce == COLOURS[1], axis=-1))
    assert len(xs) > 50  # the second run is drawn too
    assert main(["--runs", str(tmp_path / "tfpm"), "--labels", "a", "b", "--out", str(out)]) == 2
    assert "2 labels for 1 runs" in capsys.readouterr().err
    assert main(["--runs", str(tmp_path / "nope"), "--out", str(out)]) == 2
    assert "metrics.jsonl: not found" in capsys.readouterr().err
