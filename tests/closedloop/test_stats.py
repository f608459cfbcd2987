import numpy as np
import pytest
from scipy import stats

from closedloop.stats import paired_comparison


def test_paired_comparison__shift_is_detected_and_interval_covers_it():
    rng = np.random.default_rng(1)
    b = rng.normal(100.0, 10.0, size=60)
    a = b + 5.0 + rng.normal(0.0, 1.0, size=60)
    got = paired_comparison(a, b)
    assert got.n == 60
    assert got.mean_diff == pytest.approx(np.mean(a - b))
    assert got.ci_low < 5.0 < got.ci_high
    assert got.ci_high - got.ci_low < 1.0
    assert got.wilcoxon_p == pytest.approx(stats.wilcoxon(a - b).pvalue)
    assert got.wilcoxon_p < 1e-6


def test_paired_comparison__no_difference_is_not_significant():
    rng = np.random.default_rng(2)
    a = rng.normal(size=40)
    b = a + rng.normal(0.0, 1.0, size=40)
    got = paired_comparison(a, b)
    assert got.ci_low < 0.0 < got.ci_high
    assert got.wilcoxon_p > 0.05


def test_paired_comparison__identical_samples_and_bad_shapes():
    x = np.arange(5.0)
    got = paired_comparison(x, x)
    assert got.mean_diff == 0.0 and np.isnan(got.wilcoxon_p)
    with pytest.raises(ValueError, match="equal 1-d shapes"):
        paired_comparison(np.zeros(3), np.zeros(4))
