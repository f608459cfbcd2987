"""Agent: q(pi) with a habit in the trace, action precision, learning of the transitions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aifjax as ax
from aifjax.learning import dirichlet_mean, learn_model_transitions
from aifjax.policy import policy_posterior
from tests.aifjax.randmodels import random_categorical_model

_MODEL, _ = random_categorical_model(np.random.default_rng(0), f=2, s=3, o=4, a=2)
_OBS = jnp.asarray([[1, 3], [0, 2], [2, 2], [3, 0]], jnp.int32)


def test_trace__carries_q_pi_with_the_habit():
    agent = ax.make_agent(ax.AgentConfig(planner="exhaustive", depth=2, gamma=3.0))
    log_e = jnp.log(jnp.asarray([0.7, 0.1, 0.1, 0.1]))
    state = agent.init(_MODEL)._replace(log_habit=log_e)
    _, _, tr = agent.step(jax.random.key(0), _MODEL, state, _OBS[0])
    np.testing.assert_allclose(tr.q_pi, policy_posterior(tr.policy_efe.g, 3.0, log_e), rtol=1e-12)
    want = np.exp(-3.0 * np.asarray(tr.policy_efe.g) + np.asarray(log_e))
    np.testing.assert_allclose(tr.q_pi, want / want.sum(), rtol=1e-10)
    np.testing.assert_allclose(tr.action_probs, [tr.q_pi[:2].sum(), tr.q_pi[2:].sum()])


def test_learn_transitions__counts_the_posterior_pairs():
    cfg = ax.AgentConfig(
        planner="exhaustive", depth=1, learn_transitions=True, lr=0.5, forget=0.9, prior_counts=2.0
    )
    agent = ax.make_agent(cfg)
    state = agent.init(_MODEL)
    np.testing.assert_allclose(state.p_b, 2.0 * _MODEL.transitions)
    step = jax.jit(agent.step)
    traces = []
    for t in range(3):
        state, _, tr = step(jax.random.key(t), _MODEL, state, _OBS[t])
        traces.append(tr)
    want = 2.0 * _MODEL.transitions
    want = 0.9 * want  # the first step: no previous action, forgetting only
    for t in (1, 2):
        want = learn_model_transitions(
            want,
            traces[t - 1].posterior,
            traces[t].posterior,
            traces[t - 1].action,
            lr=0.5,
            forget=0.9,
        )
    np.testing.assert_allclose(state.p_b, want, rtol=1e-12)
    b = dirichlet_mean(state.p_b, -1)
    np.testing.assert_allclose(
        state.prior,
        jnp.einsum("fs,fst->ft", traces[-1].posterior, b[:, traces[-1].action]),
        rtol=1e-12,
    )


def test_learning_agent__vmap_equals_loop():
    agent = ax.make_agent(
        ax.AgentConfig(
            planner="greedy", horizon=5, learn_transitions=True, selection="stochastic", alpha=4.0
        )
    )
    state = agent.init(_MODEL)
    keys = jax.random.split(jax.random.key(3), 4)
    batched = jax.vmap(agent.step, in_axes=(0, None, None, 0))(keys, _MODEL, state, _OBS)
    for i in range(4):
        one = agent.step(keys[i], _MODEL, state, _OBS[i])
        for x, y in zip(
            jax.tree.leaves(one),
            jax.tree.leaves(jax.tree.map(lambda v, i=i: v[i], batched)),
            strict=True,
        ):
            np.testing.assert_allclose(x, y, rtol=1e-10, atol=1e-14)


def test_off_by_default__state_and_trace_as_before():
    state = ax.make_agent().init(_MODEL)
    assert state.p_b is None and state.log_habit is None


def test_bad_config_and_shapes__name_the_field():
    with pytest.raises(ValueError, match="forget"):
        ax.AgentConfig(forget=0.0)
    with pytest.raises(ValueError, match="alpha"):
        ax.AgentConfig(alpha=-1.0)
    with pytest.raises(ValueError, match="p_b"):
        ax.make_agent(ax.AgentConfig(learn_transitions=True)).init(_MODEL, jnp.ones((2, 2, 3)))
