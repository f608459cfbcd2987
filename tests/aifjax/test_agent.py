"""Agent init/step: infer, plan, act, trace; batching, seeds, compilation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aifjax as ax
from aifjax.filtering import predict
from tests.aifjax.randmodels import (
    np_mvn_logpdf,
    np_update,
    random_categorical_model,
    random_gaussian_model,
)

_MODEL, _RAW = random_gaussian_model(np.random.default_rng(0), f=2, s=5, o=3, a=2)
_OBS = jnp.asarray(np.random.default_rng(1).normal(size=(2, 3)))


@pytest.mark.parametrize("planner", ["greedy", "exhaustive"])
def test_step__infers_plans_acts_and_traces(planner):
    cfg = ax.AgentConfig(planner=planner, horizon=20, depth=3, discount=0.9, lam=0.5)
    agent = ax.make_agent(cfg)
    state = agent.init(_MODEL)
    np.testing.assert_array_equal(state.prior, _MODEL.initial)
    new, action, tr = jax.jit(agent.step)(jax.random.key(0), _MODEL, state, _OBS)
    # infer: exact Bayes per factor
    for f in range(2):
        ll = np_mvn_logpdf(_RAW["means"][f], _RAW["covs"][f], np.asarray(_OBS[f]))
        np.testing.assert_allclose(tr.posterior[f], np_update(_RAW["initial"][f], ll), atol=1e-12)
    # plan: the trace holds the planner's own numbers
    if planner == "greedy":
        want = ax.greedy_efe(
            ax.model_score_fn(0.5),
            ax.RolloutConfig(20, 0.9),
            (_MODEL, jnp.ones(2), None),
            tr.posterior,
            None,
            2,
        ).components
        assert tr.policies.shape == (2, 1)
    else:
        want = ax.exhaustive_efe(
            _MODEL, tr.posterior, ax.enumerate_policies(2, 3), jnp.ones(2), discount=0.9, lam=0.5
        )
        assert tr.policies.shape == (8, 3)
    for got_leaf, want_leaf in zip(
        jax.tree.leaves(tr.policy_efe), jax.tree.leaves(want), strict=True
    ):
        np.testing.assert_allclose(got_leaf, want_leaf, rtol=1e-10)
    # act: first action of the least-G policy; the prior moves through that action
    assert int(action) == int(tr.policies[int(np.argmin(tr.policy_efe.g)), 0])
    assert tr.action == action and action.dtype == jnp.int32
    np.testing.assert_allclose(new.prior, predict(_MODEL, tr.posterior, action))
    assert int(new.step) == 1
    np.testing.assert_allclose(tr.action_probs.sum(), 1.0)
    assert tr.predicted.shape == (2, 2, 5) and tr.one_step.g.shape == (2,)


def test_step__cycle_check_gives_the_plain_planner_s_decision():
    # a random model's greedy rollouts settle into a repeating carry: the cycle-checked planner
    # scores fewer steps and returns the same decision and (to rounding) the same EFE
    plain = ax.make_agent(ax.AgentConfig(horizon=300, discount=0.99))
    config = ax.AgentConfig(horizon=300, discount=0.99, cycle=8, cycle_from=64)
    cycled = ax.make_agent(config)
    state = plain.init(_MODEL)
    key = jax.random.key(0)
    for obs in (_OBS, -_OBS, 2.0 * _OBS):
        _, a0, t0 = jax.jit(plain.step)(key, _MODEL, state, obs)
        _, a1, t1 = jax.jit(cycled.step)(key, _MODEL, state, obs)
        assert int(a0) == int(a1)
        for x, y in zip(
            jax.tree.leaves(t0.policy_efe), jax.tree.leaves(t1.policy_efe), strict=True
        ):
            np.testing.assert_allclose(x, y, rtol=1e-12)
        weights = jnp.ones(2)
        r = ax.greedy_efe(
            ax.model_score_fn(0.5), config.rollout(), (_MODEL, weights, None), t1.posterior, None, 2
        )
        assert int(np.max(r.scored)) < 300
    with pytest.raises(ValueError, match="cycle must be >= 0"):
        ax.AgentConfig(cycle=-1)


def test_step__categorical_model_with_integer_observations():
    model, raw = random_categorical_model(np.random.default_rng(3), f=2, s=5, o=4, a=3)
    agent = ax.make_agent(ax.AgentConfig(planner="exhaustive", depth=2))
    _, action, tr = jax.jit(agent.step)(
        jax.random.key(0), model, agent.init(model), jnp.array([1, 3])
    )
    for f, o in enumerate([1, 3]):
        with np.errstate(divide="ignore"):
            want = np_update(raw["initial"][f], np.log(raw["matrix"][f][o]))
        np.testing.assert_allclose(tr.posterior[f], want, atol=1e-12)
    assert 0 <= int(action) < 3


def test_step__vmapped_seeds_give_different_draws():
    agent = ax.make_agent(
        ax.AgentConfig(planner="exhaustive", depth=1, selection="stochastic", gamma=1e-3)
    )
    state = agent.init(_MODEL)
    keys = jax.random.split(jax.random.key(42), 64)
    step = jax.jit(jax.vmap(agent.step, in_axes=(0, None, None, None)))
    _, actions, tr = step(keys, _MODEL, state, _OBS)
    # precision ~ 0: near-uniform action probabilities, so 64 seeds must not all agree
    np.testing.assert_allclose(tr.action_probs, 0.5, atol=0.01)
    assert 10 < int(actions.sum()) < 54
    _, again, _ = step(keys, _MODEL, state, _OBS)
    np.testing.assert_array_equal(actions, again)  # same keys, same draws


def test_step__batched_equals_loop_and_compiles_once():
    agent = ax.make_agent(ax.AgentConfig(horizon=15))
    rng = np.random.default_rng(5)
    obs = jnp.asarray(rng.normal(size=(6, 2, 3)))
    state = agent.init(_MODEL)
    states = jax.tree.map(lambda x: jnp.broadcast_to(x, (6, *x.shape)), state)
    keys = jax.random.split(jax.random.key(0), 6)
    batched = jax.jit(jax.vmap(agent.step, in_axes=(0, None, 0, 0)))
    new_b, act_b, tr_b = batched(keys, _MODEL, states, obs)
    single = jax.jit(agent.step)
    for i in range(6):
        new_i, act_i, tr_i = single(keys[i], _MODEL, state, obs[i])
        assert int(act_b[i]) == int(act_i)
        np.testing.assert_allclose(new_b.prior[i], new_i.prior, rtol=1e-12)
        np.testing.assert_allclose(tr_b.policy_efe.g[i], tr_i.policy_efe.g, rtol=1e-12)
    assert single._cache_size() == 1
    batched(keys, _MODEL, new_b, obs)
    assert batched._cache_size() == 1


def test_step__runs_in_float32():
    m32, _ = random_gaussian_model(np.random.default_rng(0), f=2, s=5, o=3, a=2, dtype=np.float32)
    agent = ax.make_agent(ax.AgentConfig(horizon=10))
    state, _, tr = jax.jit(agent.step)(
        jax.random.key(0), m32, agent.init(m32), _OBS.astype(jnp.float32)
    )
    assert state.prior.dtype == jnp.float32 and tr.policy_efe.g.dtype == jnp.float32
    assert np.all(np.isfinite(tr.policy_efe.g))


def test_agent_config__rejects_bad_values():
    with pytest.raises(ValueError, match="planner"):
        ax.AgentConfig(planner="mcts")
    with pytest.raises(ValueError, match="selection"):
        ax.AgentConfig(selection="greedy")
    with pytest.raises(ValueError, match="depth"):
        ax.AgentConfig(depth=0)
    with pytest.raises(ValueError, match="horizon"):
        ax.AgentConfig(horizon=0)
