import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tvenet_jax.maps.ground_truth import FREE, OCCUPIED, UNKNOWN
from tvenet_jax.maps.metrics import MapMetrics, coverage, map_metrics

U, F, O = UNKNOWN, FREE, OCCUPIED


def _case():
    gt = np.array(
        [
            [F, F, F, O],
            [F, F, O, O],
            [U, U, F, F],
            [U, O, F, U],
        ],
        np.uint8,
    )
    # pred classes: f = free, o = occupied, . = unexplored
    rows = ["ffoo", "f.oo", "ffoo", "oof."]
    occ = np.array([[1.0 if c == "o" else 0.0 for c in r] for r in rows], np.float32)
    exp = np.array([[0.0 if c == "." else 1.0 for c in r] for r in rows], np.float32)
    occ[0, 0] = 0.5  # exactly 0.5 counts as free
    exp[3, 2] = 0.51
    return np.stack([occ, exp], -1), gt


def test_known_iou_and_accuracy_numpy():
    pred, gt = _case()
    m = map_metrics(pred, gt, 0.05)
    # pred free on known cells: (0,0) (0,1) (1,0) (3,2), all correct; gt free: 8 cells
    # free: inter 4, union 8 (pred free on gt-unknown (2,0), (2,1) ignored)
    # pred occ on known: (0,2) (0,3) (1,2) (1,3) (2,2) (2,3) (3,1); gt occ: (0,3) (1,2) (1,3) (3,1)
    # occ: inter 4, union 7 (pred occ on gt-unknown (3,0) ignored)
    assert isinstance(m, MapMetrics)
    assert m.iou_free == pytest.approx(4 / 8)
    assert m.iou_occ == pytest.approx(4 / 7)
    assert m.iou_mean == pytest.approx((4 / 8 + 4 / 7) / 2)
    assert m.free_m2 == pytest.approx(4 * 0.0025)
    assert m.occ_m2 == pytest.approx(4 * 0.0025)
    assert m.acc_m2 == pytest.approx(8 * 0.0025)
    assert isinstance(m.iou_free, np.ndarray | np.floating)


def test_jit_and_vmap_match_numpy():
    pred, gt = _case()
    ref = map_metrics(pred, gt, 0.05)
    fn = jax.jit(jax.vmap(lambda p, g: map_metrics(p, g, 0.05)))
    out = fn(jnp.stack([pred, pred]), jnp.stack([gt, gt]))
    for name in ("iou_free", "iou_occ", "iou_mean", "acc_m2", "free_m2", "occ_m2"):
        np.testing.assert_allclose(np.asarray(getattr(out, name)), [getattr(ref, name)] * 2, rtol=1e-6)


def test_perfect_and_empty_maps():
    gt = np.array([[F, O], [U, F]], np.uint8)
    perfect = np.stack([np.array([[0, 1], [1, 0]], np.float32), np.ones((2, 2), np.float32)], -1)
    m = map_metrics(perfect, gt, 0.1)
    assert (m.iou_free, m.iou_occ, m.acc_m2) == (pytest.approx(1.0), pytest.approx(1.0), pytest.approx(0.03))
    m = map_metrics(np.zeros((2, 2, 2), np.float32), gt, 0.1)  # nothing explored
    assert m.iou_free == 0.0 and m.iou_occ == 0.0 and m.acc_m2 == 0.0
    with pytest.raises(ValueError, match="pred"):
        map_metrics(np.zeros((3, 3, 2)), gt, 0.1)


def test_coverage():
    gt = np.array([[F, F, O], [F, U, F], [O, F, F]], np.uint8)  # 6 free cells
    seen = np.array([[1, 1, 1], [0, 1, 0], [1, 1, 0]], bool)  # seen free: (0,0) (0,1) (2,1)
    area, ratio = coverage(seen, gt, 0.05)
    assert area == pytest.approx(3 * 0.0025) and ratio == pytest.approx(0.5)
    area_j, ratio_j = jax.jit(lambda s, g: coverage(s, g, 0.05))(jnp.asarray(seen, jnp.float32), gt)
    assert float(area_j) == pytest.approx(3 * 0.0025) and float(ratio_j) == pytest.approx(0.5)
    assert coverage(seen, np.zeros_like(gt), 0.05)[1] == 0.0
