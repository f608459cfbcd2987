"""Variational free energy and log evidence against numpy brute force, both model classes."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal

import aifjax as ax
from aifjax import mdp
from tests.aifjax.randmodels import (
    rand_stochastic,
    random_categorical_model,
    random_gaussian_model,
)

jax.config.update("jax_enable_x64", True)


def _np_log_evidence(prior, lik):
    return float(np.sum(np.log(np.sum(prior * lik, axis=-1))))


@pytest.mark.parametrize("kind", ["categorical", "gaussian"])
def test_free_energy__is_minus_log_evidence_at_the_posterior_and_above_elsewhere(kind):
    rng = np.random.default_rng(1)
    if kind == "categorical":
        model, raw = random_categorical_model(rng, f=2, s=3, o=4)
        obs = jnp.asarray([1, 3])
        lik = np.stack([raw["matrix"][f][int(obs[f])] for f in range(2)])
    else:
        model, raw = random_gaussian_model(rng, f=2, s=3, o=2)
        obs = jnp.asarray([[0.2, -0.4], [1.1, 0.3]])
        lik = np.stack(
            [
                [
                    multivariate_normal(raw["means"][f][j], raw["covs"][f][j]).pdf(obs[f])
                    for j in range(3)
                ]
                for f in range(2)
            ]
        )
    prior = model.initial
    want = _np_log_evidence(np.asarray(prior), lik)
    np.testing.assert_allclose(ax.log_evidence(model, prior, obs), want, rtol=1e-10)
    post = ax.infer_states(model, prior, obs)
    np.testing.assert_allclose(jax.jit(ax.free_energy)(model, post, prior, obs), -want, rtol=1e-10)
    other = jnp.asarray(rand_stochastic(rng, (2, 3)))
    assert float(ax.free_energy(model, other, prior, obs)) > -want + 1e-6


def test_discrete_free_energy__bounds_the_exact_log_evidence():
    rng = np.random.default_rng(2)
    a0 = rand_stochastic(rng, (3, 2, 4)).transpose(2, 0, 1)  # (O, S0, S1)
    a1 = rand_stochastic(rng, (2, 3)).T  # (O, S1)
    model = mdp.make_discrete_model(
        [a0, a1], [rand_stochastic(rng, (1, 3, 3)), rand_stochastic(rng, (1, 2, 2))],
        a_deps=[[0, 1], [1]],
    )  # fmt: skip
    obs = jnp.asarray([2, 1])
    prior = (jnp.asarray([0.2, 0.5, 0.3]), jnp.asarray([0.7, 0.3]))
    joint = np.zeros((3, 2))
    for i, j in itertools.product(range(3), range(2)):
        joint[i, j] = prior[0][i] * prior[1][j] * a0[2, i, j] * a1[1, j]
    want = np.log(joint.sum())
    np.testing.assert_allclose(ax.log_evidence(model, prior, obs), want, rtol=1e-12)
    qs = ax.infer_states(model, prior, obs)
    f = float(ax.free_energy(model, qs, prior, obs))
    assert f >= -want - 1e-12  # mean field: a bound, tight only when the posterior factorises
    # F by brute force over the joint, q factorised
    q = np.multiply.outer(np.asarray(qs[0]), np.asarray(qs[1]))
    brute = np.sum(q * (np.log(q) - np.log(np.multiply.outer(*map(np.asarray, prior)))))
    brute -= np.sum(q * (np.log(a0[2]) + np.log(a1[1])[None, :]))
    np.testing.assert_allclose(f, brute, rtol=1e-10)
