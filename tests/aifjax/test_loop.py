"""aifjax.envs and aifjax.loop: pymdp's T-maze and grid world, the same draws as pymdp's envs,
and the compiled rollout equal to the step-by-step loop, batched and continued.

The full rollout against ``pymdp.envs.rollout`` (same key, every step's outcomes, actions,
posteriors, q(pi) and learned parameters) is ``python -m benchmarks.pymdp_examples``
(``perf.pymdp_learning``): pymdp's compile is too slow for this suite.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pymdp.envs import GridWorld, TMaze

import aifjax as ax
from aifjax import envs, loop, mdp
from aifjax.mdp_agent import DiscreteAgentConfig, make_discrete_agent
from tests.aifjax.randmodels import rand_stochastic


def _model(built):
    # make_discrete_model's result: a model carrying its structure (formerly the pair)
    if isinstance(built, tuple) and len(built) == 2 and isinstance(built[0], mdp.Structure):
        return built[1], built[0]
    return built, built.structure


def _moved(b):
    return np.moveaxis(np.asarray(b), (0, -1), (-1, 0))


@pytest.mark.parametrize(
    ("ours", "theirs"),
    [
        (
            lambda: envs.tmaze(cue_validity=0.8, reward_probability=0.9),
            lambda: TMaze(cue_validity=0.8, reward_probability=0.9),
        ),
        (
            lambda: envs.grid_world((3, 4), walls=[(1, 1)], success_prob=0.8),
            lambda: GridWorld(shape=(3, 4), walls=[(1, 1)], success_prob=0.8),
        ),
    ],
)
def test_envs__pymdp_arrays_and_the_same_draws_for_the_same_key(ours, theirs):
    model, st = _model(ours())
    env_p = theirs()
    for a, b in zip(model.likelihoods, env_p.A, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-7)  # pymdp's float32 arrays
    for a, b in zip(model.transitions, env_p.B, strict=True):
        np.testing.assert_allclose(a, _moved(b), atol=1e-7)
    for a, b in zip(model.initial, env_p.D, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-7)
    # pymdp's env on our (float64) arrays: the same key gives the same states and outcomes
    from pymdp.envs import PymdpEnv

    same = PymdpEnv(
        A=list(model.likelihoods),
        B=[jnp.asarray(_moved(b)) for b in model.transitions],
        D=list(model.initial),
        A_dependencies=[list(d) for d in st.a_deps],
        B_dependencies=[list(d) for d in st.b_deps],
    )
    env = envs.discrete_env(st)
    key = jax.random.key(4)
    obs, state = jax.jit(env.reset)(key, model)
    p_obs, p_state = same.reset(key)
    np.testing.assert_array_equal(obs, np.concatenate(p_obs))
    np.testing.assert_array_equal(state, np.stack(p_state))
    step = jax.jit(env.step)
    for t in range(3):
        k = jax.random.fold_in(key, t)
        act = jnp.asarray([(t + 1) % u for u in st.num_controls], jnp.int32)
        obs, state = step(k, state, act, model)
        p_obs, p_state = same.step(k, p_state, act)
        np.testing.assert_array_equal(obs, np.concatenate(p_obs))
        np.testing.assert_array_equal(state, np.stack(p_state))


def _tmaze_agent():
    model, st = _model(envs.tmaze(reward_condition=0))
    model = model._replace(log_c=(jnp.zeros(5), jnp.asarray([0.0, 3.0, -3.0]), jnp.zeros(3)))
    return model, st, make_discrete_agent(st, DiscreteAgentConfig(depth=1))


def test_rollout__equals_the_step_by_step_loop_with_pymdps_key_splits():
    model, st, agent = _tmaze_agent()
    env = envs.discrete_env(st)
    key = jax.random.key(7)
    last, traj = jax.jit(lambda k: loop.rollout(agent, model, env, model, 5, k))(key)
    k_carry, k_reset = jax.random.split(key)
    obs, env_state = env.reset(k_reset, model)
    state = agent.init(model)
    step, env_step = jax.jit(agent.step), jax.jit(env.step)
    for t in range(5):
        k_carry, k_agent, k_env = jax.random.split(k_carry, 3)
        np.testing.assert_array_equal(traj.obs[t], obs)
        np.testing.assert_array_equal(traj.env_state[t], env_state)
        state, action, trace = step(k_agent, model, state, obs)
        np.testing.assert_array_equal(traj.action[t], action)
        np.testing.assert_allclose(traj.trace.q_pi[t], trace.q_pi, atol=1e-12)
        obs, env_state = env_step(k_env, env_state, action, model)
    np.testing.assert_array_equal(last.obs, obs)
    assert traj.action.shape == (5, 2) and traj.agent.step.shape == (5,)
    np.testing.assert_array_equal(traj.agent.step, np.arange(1, 6))


def test_rollout__vmapped_batch_equals_single_runs_and_continues_from_its_carry():
    model, st, agent = _tmaze_agent()
    env = envs.discrete_env(st)
    run = jax.jit(lambda k: loop.rollout(agent, model, env, model, 4, k))
    keys = jax.random.split(jax.random.key(1), 3)
    _, batch = jax.jit(jax.vmap(lambda k: loop.rollout(agent, model, env, model, 4, k)))(keys)
    for i in range(3):
        _, one = run(keys[i])
        np.testing.assert_array_equal(batch.obs[i], one.obs)
        np.testing.assert_array_equal(batch.action[i], one.action)
    # 2 + 2 steps, each from the carry before it, are the 4 steps of one call
    key = keys[0]
    half = jax.jit(lambda c: loop.rollout(agent, model, env, model, 2, key, carry=c))
    mid, first = half(loop.start(agent, model, env, model, key))
    _, second = half(mid)
    _, whole = run(key)
    np.testing.assert_array_equal(np.concatenate([first.action, second.action]), whole.action)
    _, light = loop.rollout(agent, model, env, model, 1, key, keep_states=False)
    assert light.agent is None


def test_rollout__gaussian_agent_in_a_factorised_model_env():
    rng = np.random.default_rng(3)
    means = np.array([[0.0, 0.0], [3.0, 1.0], [6.0, 2.0]])
    obs_model = ax.gaussian_obs(means, np.tile(np.eye(2) * 0.5, (3, 1, 1)))
    stay = np.array([[0.9, 0.1, 0.0], [0.1, 0.8, 0.1], [0.0, 0.1, 0.9]])
    drain = np.array([[1.0, 0.0, 0.0], [0.6, 0.4, 0.0], [0.1, 0.5, 0.4]])
    pref = ax.gaussian_log_preference(obs_model, np.zeros(2), np.eye(2))
    model = ax.make_model(
        [obs_model, obs_model],
        np.stack([[drain, stay], [stay, drain]]),
        np.stack([pref, pref]),
        rand_stochastic(rng, (2, 3)),
    )
    agent = ax.make_agent(ax.AgentConfig(planner="exhaustive", depth=1))
    env = envs.model_env()
    key = jax.random.key(2)
    _, traj = jax.jit(lambda k: loop.rollout(agent, model, env, model, 6, k))(key)
    assert traj.obs.shape == (6, 2, 2) and traj.action.shape == (6,)
    # the same run, stepped by hand
    k_carry, k_reset = jax.random.split(key)
    obs, env_state = env.reset(k_reset, model)
    state = agent.init(model)
    step, env_step = jax.jit(agent.step), jax.jit(env.step)
    for t in range(6):
        k_carry, k_agent, k_env = jax.random.split(k_carry, 3)
        np.testing.assert_allclose(traj.obs[t], obs, atol=1e-12)
        state, action, _ = step(k_agent, model, state, obs)
        assert int(traj.action[t]) == int(action)
        obs, env_state = env_step(k_env, env_state, action, model)


def test_envs_and_rollout__bad_input_named():
    model, st, agent = _tmaze_agent()
    env = envs.discrete_env(st)
    with pytest.raises(ValueError, match="num_steps"):
        loop.rollout(agent, model, env, model, 0, jax.random.key(0))
    _, state = env.reset(jax.random.key(0), model)
    with pytest.raises(ValueError, match="action"):
        env.step(jax.random.key(0), state, jnp.zeros(3, jnp.int32), model)
    with pytest.raises(ValueError, match="action"):
        envs.model_env().step(jax.random.key(0), state, jnp.zeros(2, jnp.int32), model)
    with pytest.raises(ValueError, match="wall"):
        envs.grid_world((2, 2), initial_position=(0, 0), walls=[(0, 0)])
    with pytest.raises(ValueError, match="Structure"):
        envs.discrete_env("tmaze")
