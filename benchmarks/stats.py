"""Paired comparisons of two controllers over common seeds (report, issue 6)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy import stats


class PairedComparison(NamedTuple):
    n: int  # number of common seeds
    mean_diff: float  # mean of (a - b)
    ci_low: float  # 95 % percentile-bootstrap interval of the mean difference
    ci_high: float
    wilcoxon_p: float  # two-sided Wilcoxon signed-rank p-value (nan when undefined)


def paired_comparison(
    a: np.ndarray, b: np.ndarray, *, resamples: int = 10_000, seed: int = 0
) -> PairedComparison:
    """Mean of a - b over paired samples, its 95 % bootstrap interval, and a Wilcoxon p-value."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired samples need equal 1-d shapes, got {a.shape} and {b.shape}")
    d = a - b
    d = d[np.isfinite(d)]
    n = d.size
    if n == 0:
        nan = float("nan")
        return PairedComparison(0, nan, nan, nan, nan)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(resamples, n))
    boot = d[idx].mean(axis=1)
    low, high = np.percentile(boot, [2.5, 97.5])
    if n >= 2 and np.any(d != 0):
        p = float(stats.wilcoxon(d, zero_method="wilcox", alternative="two-sided").pvalue)
    else:
        p = float("nan")
    return PairedComparison(n, float(d.mean()), float(low), float(high), p)
