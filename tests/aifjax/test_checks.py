"""Named errors at step time, and checks under jit through checkify."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aifjax as ax
from aifjax import mdp
from tests.aifjax.randmodels import random_categorical_model, random_gaussian_model

jax.config.update("jax_enable_x64", True)

_CAT, _ = random_categorical_model(np.random.default_rng(0), f=2, s=3, o=4)
_GAUSS, _ = random_gaussian_model(np.random.default_rng(1), f=2, s=3, o=2)


def test_step__wrong_observation_shape_is_a_named_error():
    agent = ax.make_agent(ax.AgentConfig(horizon=3))
    with pytest.raises(ValueError, match=r"obs must have shape \(F, O\) = \(2, 2\)"):
        jax.jit(agent.step)(jax.random.key(0), _GAUSS, agent.init(_GAUSS), jnp.zeros((2, 3)))
    dm = mdp.from_model(_CAT)
    dagent = ax.make_discrete_agent(dm)
    with pytest.raises(ValueError, match="one outcome per modality"):
        dagent.step(jax.random.key(0), dm, dagent.init(dm), jnp.asarray([1, 2, 3]))


def test_out_of_range_outcome__error_eagerly_nan_under_jit_never_clamped():
    with pytest.raises(ValueError, match=r"obs\[1\] = 4 is not a categorical outcome in \[0, 4\)"):
        ax.infer_states(_CAT, _CAT.initial, jnp.asarray([0, 4]))
    post = jax.jit(ax.infer_states)(_CAT, _CAT.initial, jnp.asarray([0, 4]))
    assert np.all(np.isfinite(post[0])) and np.all(np.isnan(post[1]))
    dm = mdp.from_model(_CAT)
    with pytest.raises(ValueError, match="not an integer in"):
        mdp.infer_states(dm, dm.initial, jnp.asarray([0, 7]))
    q = jax.jit(mdp.infer_states)(dm, dm.initial, jnp.asarray([0, 7]))
    assert np.all(np.isnan(q[1]))


def test_checked__names_the_failed_check_under_jit():
    def infer(model, obs):
        ax.check_observation(model, obs)
        return ax.infer_states(model, model.initial, obs)

    run = jax.jit(ax.checked(infer))
    err, _ = run(_CAT, jnp.asarray([0, 1]))
    assert err.get() is None
    err, _ = run(_CAT, jnp.asarray([0, 9]))
    with pytest.raises(Exception, match=r"outcome outside \[0, 4\)"):
        err.throw()


def test_check_model__indefinite_covariance_and_unnormalised_rows_under_jit():
    run = jax.jit(ax.checked(ax.check_model))
    assert run(_GAUSS)[0].get() is None
    bad = _GAUSS._replace(obs=_GAUSS.obs._replace(covs=-_GAUSS.obs.covs))
    assert "not positive definite" in run(bad)[0].get()
    rows = _GAUSS._replace(transitions=2.0 * _GAUSS.transitions)
    assert "transitions" in run(rows)[0].get()
    with pytest.raises(ValueError, match=r"obs\.covs .* not positive definite"):
        ax.check_model(bad)  # concrete: a ValueError at once


def test_agent_validate__checks_each_step_under_jit():
    agent = ax.make_agent(ax.AgentConfig(horizon=3, validate=True))
    step = jax.jit(ax.checked(agent.step))
    state = agent.init(_CAT)
    err, _ = step(jax.random.key(0), _CAT, state, jnp.asarray([0, 1]))
    assert err.get() is None
    err, _ = step(jax.random.key(0), _CAT, state, jnp.asarray([-1, 1]))
    assert "outside [0, 4)" in err.get()
