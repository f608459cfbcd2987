"""Fitting the likelihood from labelled samples (SPEC 6.1)."""

import tomllib

import numpy as np
import pytest

from traffic_control.fit import fit_likelihood, fitted_model_dict, label_by_count
from traffic_control.model_file import PAPER_MODEL, load_model, write_model

EDGES = (0.0, 6.0, 12.0, 18.0, 24.0, 32.0, 1e9)


def test_label_by_count__half_open_bins():
    labels = label_by_count(np.array([0, 5.9, 6, 11, 12, 31, 32, 500]), EDGES)
    assert labels.tolist() == [0, 0, 1, 1, 2, 4, 5, 5]


def test_label_by_count__out_of_range_names_index():
    with pytest.raises(ValueError, match=r"count\[1\] = -1"):
        label_by_count(np.array([3.0, -1.0]), EDGES)


def test_fit_likelihood__recovers_known_gaussians():
    """Samples from known Gaussians, labelled through counts inside each bin, are recovered."""
    truth = load_model().model
    means, sigmas = np.asarray(truth.means), np.asarray(truth.sigmas)
    rng = np.random.default_rng(0)
    n = 6000
    samples, label_count = [], []
    for j in range(6):
        x = rng.multivariate_normal(means[j], sigmas[j], n)
        x[:, 1] *= 1000.0  # the bridge's CO2 is in mg/s
        samples.append(x)
        label_count.append(np.full(n, EDGES[j] + 1.0))
    fm, fs = fit_likelihood(np.concatenate(samples), EDGES, label_count=np.concatenate(label_count))
    se = np.sqrt(np.diagonal(sigmas, axis1=1, axis2=2) / n)
    assert (np.abs(fm - means) < 5 * se).all()
    np.testing.assert_allclose(fs, sigmas, rtol=0.1, atol=0.05 * np.abs(sigmas).max())


def test_fit_likelihood__bins_by_own_count():
    rng = np.random.default_rng(1)
    count = rng.integers(0, 45, 5000).astype(float)
    x = np.stack(
        [count, 2000 * count + rng.normal(0, 5000, count.size), rng.poisson(1, count.size)], 1
    )
    fm, fs = fit_likelihood(x, EDGES)
    for j in range(6):
        assert EDGES[j] <= fm[j, 0] < min(EDGES[j + 1], 45)
    assert (np.linalg.eigvalsh(fs) > 0).all()


def test_fit_likelihood__empty_bin_is_named():
    rng = np.random.default_rng(3)
    x = np.stack([rng.uniform(0, 5.9, 50), rng.normal(0, 1, 50), rng.normal(0, 1, 50)], 1)
    with pytest.raises(ValueError, match="state 1"):
        fit_likelihood(x, EDGES)


def test_fitted_model_dict__writes_loadable_toml(tmp_path):
    with PAPER_MODEL.open("rb") as f:
        base = tomllib.load(f)
    rng = np.random.default_rng(2)
    means = np.asarray(load_model().model.means) + rng.normal(0, 0.1, (6, 3))
    sigmas = np.asarray(load_model().model.sigmas) * 1.1
    d = fitted_model_dict(base, means, sigmas, name="fitted", edges=EDGES)
    path = tmp_path / "fitted.toml"
    write_model(path, d)
    spec = load_model(path)
    assert spec.name == "fitted"
    np.testing.assert_array_equal(spec.model.means, means)
    np.testing.assert_array_equal(spec.model.sigmas, sigmas)
    np.testing.assert_array_equal(spec.model.pref_cov, sigmas[0])
    assert spec.fit.count_bin_edges == EDGES
    assert base["model"]["name"] == "paper"  # base untouched
