"""Information gain: exact categorical MI, Gaussian pairwise-distance bounds vs Monte Carlo."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.stats import norm

import aifjax as ax
from aifjax.epistemic import (
    gaussian_mi_table,
    gaussian_pairwise_chernoff,
    gaussian_pairwise_kl,
    mi_table,
    pairwise_mixture_mi,
)
from tests.aifjax.randmodels import (
    SIZES,
    np_categorical_mi,
    np_entropy,
    np_gauss_bhattacharyya,
    np_gauss_kl,
    np_gaussian_mi_mc,
    np_pairwise,
    np_pairwise_mi,
    rand_spd,
    rand_stochastic,
)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("s", SIZES)
@pytest.mark.parametrize("o", [1, 3])
def test_categorical_mi__brute_force(s, o, dtype):
    rng = np.random.default_rng(s * 3 + o)
    mat = np.swapaxes(rand_stochastic(rng, (s, o), zeros=True), 0, 1)
    q = rand_stochastic(rng, (s,), zeros=True)
    obs = ax.categorical_obs(mat.astype(dtype))
    table = mi_table(obs)
    got = ax.information_gain(obs, table, jnp.asarray(q, dtype))
    assert got.shape == () and got.dtype == dtype
    tol = 1e-5 if dtype == np.float32 else 1e-12
    np.testing.assert_allclose(got, np_categorical_mi(q, mat), atol=tol)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("s", SIZES)
def test_pairwise_divergences__match_numpy(s, dtype):
    rng = np.random.default_rng(20 + s)
    means, covs = rng.normal(size=(s, 3)), rand_spd(rng, (s,), 3)
    obs = ax.gaussian_obs(means.astype(dtype), covs.astype(dtype))
    tol = 1e-3 if dtype == np.float32 else 1e-9
    kl = gaussian_pairwise_kl(obs)
    assert kl.shape == (s, s) and kl.dtype == dtype
    np.testing.assert_allclose(kl, np_pairwise(means, covs, np_gauss_kl), rtol=tol, atol=tol)
    bh = gaussian_pairwise_chernoff(obs, 0.5)
    np.testing.assert_allclose(
        bh, np_pairwise(means, covs, np_gauss_bhattacharyya), rtol=tol, atol=tol
    )


@pytest.mark.parametrize("alpha", [0.2, 0.5, 0.9])
def test_chernoff__matches_numerical_integral_1d(alpha):
    m = np.array([[0.0], [1.3]])
    c = np.array([[[0.5]], [[2.0]]])
    dmat = gaussian_pairwise_chernoff(ax.gaussian_obs(m, c), alpha)
    p0, p1 = norm(0.0, np.sqrt(0.5)), norm(1.3, np.sqrt(2.0))
    integral, _ = quad(lambda x: p0.pdf(x) ** alpha * p1.pdf(x) ** (1 - alpha), -30, 30)
    np.testing.assert_allclose(dmat[0, 1], -np.log(integral), rtol=1e-8)
    np.testing.assert_allclose(np.diag(dmat), 0.0, atol=1e-12)


def test_pairwise_mixture_mi__matches_numpy_and_kernel_form():
    rng = np.random.default_rng(5)
    means, covs = rng.normal(size=(5, 2)), rand_spd(rng, (5,), 2)
    obs = ax.gaussian_obs(means, covs)
    q = rand_stochastic(rng, (5,), zeros=True)
    for est, fn in (("kl", np_gauss_kl), ("bhattacharyya", np_gauss_bhattacharyya)):
        table = gaussian_mi_table(obs, est)
        want = np_pairwise_mi(q, np_pairwise(means, covs, fn))
        np.testing.assert_allclose(pairwise_mixture_mi(jnp.asarray(q), table.divergence), want)
        np.testing.assert_allclose(ax.information_gain(obs, table, jnp.asarray(q)), want)


@pytest.mark.parametrize("seed", range(6))
def test_gaussian_bounds__bracket_monte_carlo(seed):
    # Kolchinsky & Tracey: Bhattacharyya estimate <= I(S; O) <= KL estimate. The Monte Carlo
    # oracle must fall inside [lower - 4 se, upper + 4 se] on random models; the bracket width is
    # the estimators' worst-case error.
    rng = np.random.default_rng(100 + seed)
    s, o = (3, 5)[seed % 2], (1, 2, 3)[seed % 3]
    means, covs = rng.normal(scale=1.5, size=(s, o)), rand_spd(rng, (s,), o)
    q = rand_stochastic(rng, (s,))
    obs = ax.gaussian_obs(means, covs)
    lo = float(ax.information_gain(obs, gaussian_mi_table(obs, "bhattacharyya"), q))
    hi = float(ax.information_gain(obs, gaussian_mi_table(obs, "kl"), q))
    mid = float(ax.information_gain(obs, gaussian_mi_table(obs, "mean"), q))
    mc, se = np_gaussian_mi_mc(rng, q, means, covs, 20_000)
    assert lo <= mid <= hi
    assert lo - 4 * se <= mc <= hi + 4 * se, (lo, mc, hi, se)
    assert hi <= np_entropy(q) + 1e-12


def test_gaussian_mi__identical_components_give_zero_and_separated_give_entropy():
    q = jnp.array([0.2, 0.5, 0.3])
    same = ax.gaussian_obs(np.zeros((3, 2)), np.broadcast_to(np.eye(2), (3, 2, 2)).copy())
    for est in ("kl", "bhattacharyya", "mean"):
        np.testing.assert_allclose(
            ax.information_gain(same, gaussian_mi_table(same, est), q), 0.0, atol=1e-12
        )
    far = ax.gaussian_obs(
        np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0]]),
        np.broadcast_to(np.eye(2), (3, 2, 2)).copy(),
    )
    for est in ("kl", "bhattacharyya"):
        np.testing.assert_allclose(
            ax.information_gain(far, gaussian_mi_table(far, est), q),
            np_entropy(np.asarray(q)),
            rtol=1e-9,
        )


def test_mi_table__rejects_unknown_estimator():
    obs = ax.gaussian_obs(np.zeros((2, 1)), np.ones((2, 1, 1)))
    with pytest.raises(ValueError, match="estimator must be"):
        gaussian_mi_table(obs, "renyi")


_rng = np.random.default_rng(7)
_G_MEANS, _G_COVS = _rng.normal(size=(5, 2)), rand_spd(_rng, (5,), 2)
_GOBS = ax.gaussian_obs(_G_MEANS, _G_COVS)
_GTABLES = {e: gaussian_mi_table(_GOBS, e) for e in ("kl", "bhattacharyya", "mean")}
_COBS = ax.categorical_obs(np.swapaxes(rand_stochastic(_rng, (5, 4), zeros=True), 0, 1))
_CTABLE = mi_table(_COBS)
_ig = jax.jit(ax.information_gain)

_belief = st.lists(st.floats(0.0, 1.0), min_size=5, max_size=5).filter(lambda x: sum(x) > 1e-3)


@settings(max_examples=25, deadline=None)
@given(_belief)
def test_information_gain__between_zero_and_entropy(b):
    q = np.asarray(b) / np.sum(b)
    h = np_entropy(q)
    for obs, table in [(_COBS, _CTABLE)] + [(_GOBS, t) for t in _GTABLES.values()]:
        ig = float(_ig(obs, table, jnp.asarray(q)))
        assert -1e-12 <= ig <= h + 1e-12
