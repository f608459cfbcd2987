"""Derived values follow the parameters: edited models, and jax.grad through the covariances."""

import jax
import jax.numpy as jnp
import numpy as np

import aifjax as ax
from tests.aifjax.randmodels import random_gaussian_model

jax.config.update("jax_enable_x64", True)

_RNG = np.random.default_rng(0)
_MODEL, _RAW = random_gaussian_model(_RNG, f=2, s=3, o=2, a=2)
_BELIEF = jnp.asarray([[0.2, 0.5, 0.3], [0.6, 0.1, 0.3]])
_OBS = jnp.asarray([[0.3, -0.2], [1.0, 0.4]])


def _terms(model):
    # one-step information gain and log-likelihood: both read the covariances
    terms, _ = ax.one_step_efe(model, _BELIEF, jnp.ones(2), 0.5)
    return terms, ax.filtering.model_log_likelihood(model, _OBS)


def test_edited_model__evaluates_as_the_rebuilt_one():
    scaled = jax.tree.map(lambda x: x, _MODEL)._replace(
        obs=_MODEL.obs._replace(covs=2.5 * _MODEL.obs.covs)
    )
    obs = [ax.gaussian_obs(_RAW["means"][f], 2.5 * _RAW["covs"][f]) for f in range(2)]
    rebuilt = ax.make_model(obs, _RAW["transitions"], _RAW["log_preference"], _RAW["initial"])
    (got, ll_got), (want, ll_want) = _terms(scaled), _terms(rebuilt)
    np.testing.assert_allclose(got.info_gain, want.info_gain, rtol=1e-12)
    np.testing.assert_allclose(ll_got, ll_want, rtol=1e-12)
    # and the edit changed them (the old cached leaves would not have)
    assert not np.allclose(got.info_gain, _terms(_MODEL)[0].info_gain)


def test_grad_wrt_covariances__matches_finite_differences():
    def f(covs):
        m = _MODEL._replace(obs=_MODEL.obs._replace(covs=covs))
        terms, ll = _terms(m)
        return jnp.sum(terms.info_gain) + 0.1 * jnp.sum(ll)

    covs = _MODEL.obs.covs
    grad = jax.jit(jax.grad(f))(covs)
    f = jax.jit(f)
    assert np.max(np.abs(grad)) > 1e-3  # not the exact 0 of a stale cache
    # central differences along a symmetric direction (a covariance stays symmetric)
    d = jnp.asarray(_RNG.normal(size=covs.shape))
    d = d + jnp.swapaxes(d, -1, -2)
    eps = 1e-5
    fd = (f(covs + eps * d) - f(covs - eps * d)) / (2 * eps)
    np.testing.assert_allclose(jnp.sum(grad * d), fd, rtol=1e-6)


def test_agent_step__after_an_edit_equals_a_rebuild():
    agent = ax.make_agent(ax.AgentConfig(horizon=8))
    edited = _MODEL._replace(obs=_MODEL.obs._replace(means=_MODEL.obs.means + 1.0))
    obs = [ax.gaussian_obs(_RAW["means"][f] + 1.0, _RAW["covs"][f]) for f in range(2)]
    rebuilt = ax.make_model(obs, _RAW["transitions"], _RAW["log_preference"], _RAW["initial"])
    step = jax.jit(agent.step)
    key = jax.random.key(0)
    _, _, t1 = step(key, edited, agent.init(edited), _OBS)
    _, _, t2 = step(key, rebuilt, agent.init(rebuilt), _OBS)
    for x, y in zip(jax.tree.leaves(t1), jax.tree.leaves(t2), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-14)
