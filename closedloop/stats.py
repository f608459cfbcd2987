"""Paired comparisons of two controllers over common seeds (the report's tables)."""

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
    """Mean of a - b over paired samples, its 95 % bootstrap interval, and a Wilcoxon p-value.

    Pairs with a non-finite difference are dropped. The interval is scipy's percentile bootstrap
    (an interval of a single pair, or of identical differences, is that value).
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired samples need equal 1-d shapes, got {a.shape} and {b.shape}")
    d = a - b
    d = d[np.isfinite(d)]
    n = d.size
    nan = float("nan")
    if n == 0:
        return PairedComparison(0, nan, nan, nan, nan)
    mean = float(d.mean())
    if n == 1 or np.all(d == d[0]):
        low = high = mean  # no spread to resample
    else:
        ci = stats.bootstrap(
            (d,), np.mean, n_resamples=resamples, method="percentile", rng=seed
        ).confidence_interval
        low, high = float(ci.low), float(ci.high)
    p = nan
    if n >= 2 and np.any(d != 0):
        p = float(stats.wilcoxon(d, zero_method="wilcox", alternative="two-sided").pvalue)
    return PairedComparison(n, mean, low, high, p)
