"""Random models and plain numpy/scipy brute-force oracles for the generic-core tests."""

from __future__ import annotations

import itertools

import numpy as np
from scipy.special import logsumexp as np_logsumexp
from scipy.stats import multivariate_normal

import aifjax as ax

# Sizes include 1 (the degenerate case) and an odd prime (no accidental symmetry).
SIZES = (1, 2, 5)


def rand_stochastic(rng: np.random.Generator, shape: tuple[int, ...], zeros: bool = False):
    """Random distributions over the last axis; with ``zeros`` some entries are exactly 0."""
    x = rng.gamma(1.0, size=shape)
    if zeros and shape[-1] > 1:
        mask = rng.random(shape) < 0.3
        mask[..., 0] = False  # keep every row valid
        x = np.where(mask, 0.0, x)
    return x / x.sum(axis=-1, keepdims=True)


def rand_spd(rng: np.random.Generator, shape: tuple[int, ...], o: int) -> np.ndarray:
    a = rng.normal(size=(*shape, o, o))
    return a @ np.swapaxes(a, -1, -2) / o + 0.3 * np.eye(o)


def gaussian_factor_params(rng, f: int, s: int, o: int, spread: float = 2.0):
    means = rng.normal(scale=spread, size=(f, s, o))
    covs = rand_spd(rng, (f, s), o)
    return means, covs


def random_gaussian_model(rng, f=2, s=3, o=2, a=2, dtype=np.float64, zeros=False):
    means, covs = gaussian_factor_params(rng, f, s, o)
    obs = [ax.gaussian_obs(means[i].astype(dtype), covs[i].astype(dtype)) for i in range(f)]
    trans = rand_stochastic(rng, (f, a, s, s), zeros=zeros).astype(dtype)
    lp = rng.normal(size=(f, s)).astype(dtype)
    init = rand_stochastic(rng, (f, s)).astype(dtype)
    return ax.make_model(obs, trans, lp, init), dict(
        means=means, covs=covs, transitions=trans, log_preference=lp, initial=init
    )


def random_categorical_model(rng, f=2, s=3, o=4, a=2, dtype=np.float64, zeros=False):
    mats = np.swapaxes(rand_stochastic(rng, (f, s, o), zeros=zeros), -1, -2)  # (F, O, S)
    obs = [ax.categorical_obs(mats[i].astype(dtype)) for i in range(f)]
    trans = rand_stochastic(rng, (f, a, s, s), zeros=zeros).astype(dtype)
    lp = rng.normal(size=(f, s)).astype(dtype)
    init = rand_stochastic(rng, (f, s)).astype(dtype)
    return ax.make_model(obs, trans, lp, init), dict(
        matrix=mats, transitions=trans, log_preference=lp, initial=init
    )


# ---------------------------------------------------------------- numpy oracles


def np_mvn_logpdf(means, covs, o):
    return np.array(
        [multivariate_normal(means[j], covs[j]).logpdf(o) for j in range(means.shape[0])]
    )


def np_update(prior, loglik):
    with np.errstate(divide="ignore"):
        z = np.log(prior) + loglik
    z = z - z.max()
    p = np.exp(z)
    return p / p.sum()


def np_entropy(p):
    p = np.asarray(p, dtype=np.float64)
    nz = p > 0
    return -np.sum(p[nz] * np.log(p[nz]))


def np_categorical_mi(q, mat):
    """Brute force sum_{s,o} p(s,o) log(p(s,o) / (p(s) p(o)))."""
    po = mat @ q
    total = 0.0
    for s_, o_ in itertools.product(range(mat.shape[1]), range(mat.shape[0])):
        joint = q[s_] * mat[o_, s_]
        if joint > 0:
            total += joint * np.log(joint / (q[s_] * po[o_]))
    return total


def np_gauss_kl(m0, c0, m1, c1):
    o = m0.shape[0]
    inv1 = np.linalg.inv(c1)
    d = m1 - m0
    return 0.5 * (
        np.trace(inv1 @ c0)
        + d @ inv1 @ d
        - o
        + np.log(np.linalg.det(c1))
        - np.log(np.linalg.det(c0))
    )


def np_gauss_bhattacharyya(m0, c0, m1, c1):
    c = 0.5 * (c0 + c1)
    d = m0 - m1
    return 0.125 * d @ np.linalg.inv(c) @ d + 0.5 * np.log(
        np.linalg.det(c) / np.sqrt(np.linalg.det(c0) * np.linalg.det(c1))
    )


def np_pairwise(means, covs, fn):
    s = means.shape[0]
    return np.array(
        [[fn(means[i], covs[i], means[j], covs[j]) for j in range(s)] for i in range(s)]
    )


def np_pairwise_mi(q, dmat):
    total = 0.0
    for i in range(q.shape[0]):
        if q[i] > 0:
            with np.errstate(divide="ignore"):
                total -= q[i] * np_logsumexp(np.log(q) - dmat[i])
    return total


def np_gaussian_mi_mc(rng, q, means, covs, n):
    """Monte Carlo I(S; O) = E[log p(o|s) - log p(o)] and its standard error."""
    counts = rng.multinomial(n, q)
    states = np.repeat(np.arange(q.shape[0]), counts)
    o = np.concatenate(
        [rng.multivariate_normal(means[j], covs[j], size=c) for j, c in enumerate(counts)]
    )
    logs = np.stack(
        [multivariate_normal(means[j], covs[j]).logpdf(o).reshape(n) for j in range(q.shape[0])],
        axis=1,
    )
    with np.errstate(divide="ignore"):
        log_po = np_logsumexp(logs + np.log(q)[None, :], axis=1)
    vals = logs[np.arange(n), states] - log_po
    return vals.mean(), vals.std(ddof=1) / np.sqrt(n)
