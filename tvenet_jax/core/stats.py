"""Confidence intervals for per-episode results (numpy only)."""

from __future__ import annotations

import math

import numpy as np

# Student-t 97.5 % quantiles for 1..30 degrees of freedom; beyond that the normal 1.96 is within 1.5 %.
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
         2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def t975(df: int) -> float:
    return _T975[df - 1] if 1 <= df <= len(_T975) else 1.96


def mean_ci95(values) -> tuple[float, float]:
    """(mean, half-width of the two-sided 95 % t confidence interval of the mean); half-width nan for one value."""
    x = np.asarray(values, np.float64).reshape(-1)
    if x.size == 0:
        raise ValueError("mean_ci95 needs at least one value")
    if x.size == 1:
        return float(x[0]), math.nan
    return float(x.mean()), float(t975(x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))


def paired_diff_ci95(a, b) -> tuple[float, float]:
    """Mean and 95 % half-width of the per-episode difference a - b (same episodes, same seeds)."""
    return mean_ci95(np.asarray(a, np.float64) - np.asarray(b, np.float64))
