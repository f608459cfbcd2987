"""Fitting state-conditional Gaussians from labelled samples."""

import numpy as np
import pytest

import aifjax as ax


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_fit_gaussians__matches_numpy_sample_moments(dtype):
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 3, size=300)
    x = rng.normal(size=(300, 2)) * (labels[:, None] + 1) + labels[:, None] * 5.0
    obs = ax.fit_gaussians(x.astype(dtype), labels, 3)
    assert obs.means.dtype == dtype and obs.means.shape == (3, 2) and obs.covs.shape == (3, 2, 2)
    tol = 1e-5 if dtype == np.float32 else 1e-12
    for j in range(3):
        xj = x[labels == j]
        np.testing.assert_allclose(obs.means[j], xj.mean(axis=0), rtol=tol)
        np.testing.assert_allclose(obs.covs[j], np.cov(xj, rowvar=False), rtol=tol, atol=tol)


def test_fit_gaussians__recovers_true_parameters():
    rng = np.random.default_rng(1)
    means = np.array([[0.0, 1.0, 2.0], [10.0, 0.0, -3.0]])
    cov = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.2], [0.0, 0.2, 0.5]])
    labels = np.repeat([0, 1], 20_000)
    x = np.concatenate([rng.multivariate_normal(m, cov, size=20_000) for m in means])
    obs = ax.fit_gaussians(x, labels, 2)
    np.testing.assert_allclose(obs.means, means, atol=0.05)
    np.testing.assert_allclose(obs.covs, np.stack([cov, cov]), atol=0.06)


def test_fit_gaussians__clear_errors():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(20, 3))
    labels = np.array([0] * 18 + [1] * 2)
    with pytest.raises(ValueError, match=r"state 1 has 2 samples; at least 4"):
        ax.fit_gaussians(x, labels, 2)
    with pytest.raises(ValueError, match=r"state 2 has 0 samples"):
        ax.fit_gaussians(x, np.array([0, 1] * 10), 3)
    collinear = np.stack([np.arange(10.0), 2 * np.arange(10.0)], axis=1)
    with pytest.raises(ValueError, match=r"state 0: the fitted covariance .* is singular"):
        ax.fit_gaussians(collinear, np.zeros(10, int), 1)
    ax.fit_gaussians(collinear, np.zeros(10, int), 1, ridge=1e-3)  # a ridge makes it regular
    with pytest.raises(ValueError, match=r"labels must have shape \(N,\) = \(20,\)"):
        ax.fit_gaussians(x, labels[:5], 2)
    with pytest.raises(ValueError, match=r"labels must lie in \[0, 2\)"):
        ax.fit_gaussians(x, np.full(20, 2), 2)
    with pytest.raises(ValueError, match=r"samples must have shape \(N, O\)"):
        ax.fit_gaussians(x[:, 0], labels, 2)
