"""Map quality and coverage metrics (OccAnt's measure). Jittable; numpy inputs give numpy outputs."""

from __future__ import annotations

import flax.struct

from tvenet_jax.maps.frames import array_namespace
from tvenet_jax.maps.ground_truth import FREE, OCCUPIED


@flax.struct.dataclass
class MapMetrics:
    """Scalars (float32[] each; leading axes if computed under vmap).

    iou_free, iou_occ: intersection over union of predicted vs ground-truth free / occupied cells, over
                       cells the ground truth knows (0 when the union is empty); iou_mean = their average.
    free_m2, occ_m2:   correctly classified free / occupied area in m^2; acc_m2 = free_m2 + occ_m2.
    """

    iou_free: object
    iou_occ: object
    iou_mean: object
    acc_m2: object
    free_m2: object
    occ_m2: object


def iou(xp, pred, gt):
    """Intersection over union of two boolean masks (0 when the union is empty); xp is numpy or jax.numpy."""
    inter = xp.sum(pred & gt).astype(xp.float32)
    union = xp.sum(pred | gt).astype(xp.float32)
    return xp.where(union > 0, inter / xp.maximum(union, 1.0), xp.float32(0.0))


def classify(pred):
    """pred float[..., 2] (occupied, explored) -> (free, occupied) bool masks, thresholded at 0.5."""
    explored = pred[..., 1] > 0.5
    return explored & (pred[..., 0] <= 0.5), explored & (pred[..., 0] > 0.5)


def map_metrics(pred, gt_labels, res: float) -> MapMetrics:
    """pred float[M, M, 2] (occupied, explored probabilities), gt_labels int[M, M] (UNKNOWN/FREE/OCCUPIED).

    Predictions are thresholded at 0.5: free = explored > 0.5 & occ <= 0.5, occupied = explored > 0.5 &
    occ > 0.5; cells whose ground truth is unknown are left out.
    """
    xp = array_namespace(pred, gt_labels)
    if pred.shape[:-1] != gt_labels.shape or pred.shape[-1] != 2:
        raise ValueError(
            f"pred must be float[M, M, 2] matching gt_labels [M, M]; got {pred.shape} and {gt_labels.shape}"
        )
    known = gt_labels != 0
    p_free, p_occ = classify(pred)
    p_free, p_occ = p_free & known, p_occ & known
    g_free, g_occ = gt_labels == FREE, gt_labels == OCCUPIED
    iou_free, iou_occ = iou(xp, p_free, g_free), iou(xp, p_occ, g_occ)
    cell = xp.float32(res * res)
    free_m2 = xp.sum(p_free & g_free).astype(xp.float32) * cell
    occ_m2 = xp.sum(p_occ & g_occ).astype(xp.float32) * cell
    return MapMetrics(
        iou_free=iou_free, iou_occ=iou_occ, iou_mean=(iou_free + iou_occ) / 2, acc_m2=free_m2 + occ_m2,
        free_m2=free_m2, occ_m2=occ_m2,
    )


def coverage(seen, gt_labels, res: float):
    """(area_m2, ratio): area of ground-truth free cells that are seen (seen/explored > 0.5, bool accepted),
    and its fraction of all ground-truth free area (0 when the scene has no free cell)."""
    xp = array_namespace(seen, gt_labels)
    if seen.shape != gt_labels.shape:
        raise ValueError(f"seen {seen.shape} and gt_labels {gt_labels.shape} must have the same [M, M] shape")
    g_free = gt_labels == FREE
    hit = xp.sum((seen.astype(xp.float32) > 0.5) & g_free).astype(xp.float32)
    total = xp.sum(g_free).astype(xp.float32)
    area = hit * xp.float32(res * res)
    return area, xp.where(total > 0, hit / xp.maximum(total, 1.0), xp.float32(0.0))
