"""DQN baseline (SPEC 7): input/reward, network, replay buffer, update, epsilon, learning on a tiny
fake environment, determinism. Config, checkpoints and the controller: test_dqn_files.py."""

from __future__ import annotations

import functools
import hashlib

import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings

from traffic_control import dqn
from traffic_control.types import Measurement, Observation

# A small config for the learning tests: same code paths, a fraction of the cost.
SMALL = dqn.DQNConfig(
    hidden=(32, 32),
    buffer_capacity=2000,
    batch_size=32,
    learning_starts=32,
    learning_rate=3e-3,
    gamma=0.5,
    target_sync=50,
)


def _np_params(params):
    layers = params["params"]
    return [
        (np.asarray(layers[f"Dense_{i}"]["kernel"]), np.asarray(layers[f"Dense_{i}"]["bias"]))
        for i in range(len(layers))
    ]


def _np_q(params, x):
    """Brute-force MLP forward pass in numpy (the oracle for q_values)."""
    h = np.asarray(x, np.float64)
    layers = _np_params(params)
    for i, (w, b) in enumerate(layers):
        h = h @ w + b
        if i < len(layers) - 1:
            h = np.maximum(h, 0.0)
    return h


def _transitions(n, seed=0, obs_dim=dqn.OBS_DIM):
    rng = np.random.default_rng(seed)
    return dqn.Transition(
        obs=jnp.asarray(rng.normal(size=(n, obs_dim)), jnp.float32),
        action=jnp.asarray(rng.integers(0, 2, n), jnp.int32),
        reward=jnp.asarray(np.arange(n), jnp.float32),  # the reward doubles as an id
        next_obs=jnp.asarray(rng.normal(size=(n, obs_dim)), jnp.float32),
        done=jnp.zeros((n,), jnp.float32),
    )


# ---------------------------------------------------------------------------------------------
# Input vector and reward


def test_obs_vector__order_dtype_and_batch():
    obs = Observation(
        count=jnp.array([3, 7]), co2=jnp.array([12345.5, 678.0]), bus=jnp.array([1, 2])
    )
    vec = dqn.obs_vector(obs)
    assert vec.dtype == jnp.float32 and vec.shape == (6,)
    np.testing.assert_array_equal(vec, np.array([3, 7, 12345.5, 678.0, 1, 2], np.float32))
    batch = jax.tree.map(lambda x: jnp.stack([x, 2 * x]), obs)
    np.testing.assert_array_equal(dqn.obs_vector(batch)[1], 2 * np.asarray(vec))


def test_obs_vector__bad_shape_names_field():
    with pytest.raises(ValueError, match=r"Observation\.co2"):
        dqn.obs_vector(Observation(jnp.zeros(2), jnp.zeros(3), jnp.zeros(2)))


@settings(max_examples=20, deadline=None)
@given(
    idle=st.lists(st.floats(0, 500), min_size=2, max_size=2),
    co2=st.lists(st.floats(0, 2e5), min_size=2, max_size=2),
    bus=st.lists(st.integers(0, 5), min_size=2, max_size=2),
)
def test_reward__matches_spec7_formula(idle, co2, bus):
    m = Measurement(
        time=jnp.asarray(10.0),
        count=jnp.asarray([5, 5]),
        heavy=jnp.asarray(bus),
        bus=jnp.asarray(bus),
        co2=jnp.asarray(co2),
        idle=jnp.asarray(idle),
        weather=jnp.asarray(False),
    )
    expected = -(sum(idle)) - 1e-4 * sum(co2) - 0.5 * sum(bus)
    np.testing.assert_allclose(float(dqn.reward(m)), expected, rtol=1e-5, atol=1e-3)


def test_reward__batched_equals_single_and_uses_config_weights():
    m = Measurement(
        time=jnp.asarray([10.0, 20.0]),
        count=jnp.asarray([[1, 2], [3, 4]]),
        heavy=jnp.zeros((2, 2)),
        bus=jnp.asarray([[1, 0], [0, 2]]),
        co2=jnp.asarray([[1000.0, 2000.0], [0.0, 500.0]]),
        idle=jnp.asarray([[3.0, 4.0], [10.0, 0.0]]),
        weather=jnp.asarray([False, False]),
    )
    batched = dqn.reward(m)
    singles = [dqn.reward(jax.tree.map(lambda x, i=i: x[i], m)) for i in range(2)]
    np.testing.assert_allclose(batched, singles)
    only_idle = dqn.DQNConfig().replace(reward_co2=0.0, reward_bus=0.0)
    np.testing.assert_allclose(dqn.reward(m, only_idle), [-7.0, -10.0])


# ---------------------------------------------------------------------------------------------
# Network


def test_network__shapes_dtype_and_numpy_oracle():
    params = dqn.network_init(jax.random.key(0), dqn.DQNConfig())
    shapes = [(w.shape, b.shape) for w, b in _np_params(params)]
    assert shapes == [((6, 128), (128,)), ((128, 128), (128,)), ((128, 2), (2,))]
    x = np.random.default_rng(1).normal(size=(5, 6)) * np.array([10, 10, 3e4, 3e4, 1, 1])
    q = dqn.q_values(params, jnp.asarray(x))
    assert q.shape == (5, 2) and q.dtype == jnp.float32
    np.testing.assert_allclose(q, _np_q(params, x), rtol=1e-4, atol=1e-2)
    np.testing.assert_allclose(dqn.q_values(params, jnp.asarray(x[2])), q[2], rtol=1e-6)
    np.testing.assert_allclose(jax.jit(dqn.q_values)(params, jnp.asarray(x)), q, rtol=1e-6)


def test_network__bad_input_shape():
    params = dqn.network_init(jax.random.key(0), SMALL)
    with pytest.raises(ValueError, match="obs_vec"):
        dqn.q_values(params, jnp.zeros((4, 5)))


def test_act__greedy_at_eps0_uniform_at_eps1():
    params = dqn.network_init(jax.random.key(3), SMALL)
    x = jnp.asarray(np.random.default_rng(0).normal(size=(400, 6)) * 10, jnp.float32)
    keys = jax.random.split(jax.random.key(4), 400)
    greedy = jax.vmap(dqn.act, in_axes=(0, None, 0, None))(keys, params, x, 0.0)
    np.testing.assert_array_equal(greedy, np.argmax(_np_q(params, x), axis=1))
    random = jax.vmap(dqn.act, in_axes=(0, None, 0, None))(keys, params, x, 1.0)
    assert random.dtype == jnp.int32
    assert 150 < int(random.sum()) < 250  # Binomial(400, 0.5): mean 200, sd 10
    assert not np.array_equal(random, greedy)


# ---------------------------------------------------------------------------------------------
# Replay buffer


def test_buffer__wraps_around_overwriting_the_oldest():
    buf = dqn.buffer_init(5)
    t = _transitions(7)
    for i in range(7):
        buf = dqn.buffer_add(buf, jax.tree.map(lambda x, i=i: x[i], t))
        assert int(buf.size) == min(i + 1, 5) and int(buf.ptr) == (i + 1) % 5
    # slots 0, 1 were overwritten by transitions 5, 6; slots 2-4 still hold 2-4
    np.testing.assert_array_equal(buf.data.reward, [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(buf.data.obs[1], t.obs[6])
    np.testing.assert_array_equal(buf.data.next_obs[4], t.next_obs[4])
    np.testing.assert_array_equal(buf.data.action[0], t.action[5])


@settings(max_examples=10, deadline=None)
@given(
    capacity=st.sampled_from([1, 4, 7]),
    chunks=st.lists(st.sampled_from([1, 3, 9]), min_size=1, max_size=4),
    mask_seed=st.integers(0, 2**16),
)
def test_buffer__batched_masked_add_equals_single_adds(capacity, chunks, mask_seed):
    rng = np.random.default_rng(mask_seed)
    batched = dqn.buffer_init(capacity)
    single = dqn.buffer_init(capacity)
    start = 0
    for n in chunks:
        t = _transitions(n, seed=start)
        t = t._replace(reward=t.reward + start)
        valid = rng.random(n) < 0.7
        batched = dqn.buffer_add(batched, t, valid=jnp.asarray(valid))
        for i in np.flatnonzero(valid):
            single = dqn.buffer_add(single, jax.tree.map(lambda x, i=i: x[i], t))
        start += n
    for a, b in zip(jax.tree.leaves(batched), jax.tree.leaves(single), strict=True):
        np.testing.assert_array_equal(a, b)


def test_buffer__add_is_jittable_and_checks_shapes():
    buf = dqn.buffer_init(10)
    t = _transitions(3)
    np.testing.assert_array_equal(
        jax.jit(dqn.buffer_add)(buf, t).data.reward, dqn.buffer_add(buf, t).data.reward
    )
    with pytest.raises(ValueError, match=r"Transition\.next_obs"):
        dqn.buffer_add(buf, t._replace(next_obs=jnp.zeros((3, 5))))
    with pytest.raises(ValueError, match=r"Transition\.action"):
        dqn.buffer_add(buf, t._replace(action=jnp.zeros((2,), jnp.int32)))
    with pytest.raises(ValueError, match="valid"):
        dqn.buffer_add(buf, t, valid=jnp.ones((4,), bool))
    with pytest.raises(ValueError, match="capacity"):
        dqn.buffer_init(0)


def test_buffer_sample__only_filled_slots_and_uniform():
    buf = dqn.buffer_add(dqn.buffer_init(100), _transitions(10))  # ids 0..9 in slots 0..9
    batch = dqn.buffer_sample(jax.random.key(0), buf, 20_000)
    ids = np.asarray(batch.reward).astype(int)
    assert ids.min() >= 0 and ids.max() <= 9
    counts = np.bincount(ids, minlength=10)
    chi2 = ((counts - 2000) ** 2 / 2000).sum()
    assert chi2 < 33.7  # chi-square, 9 dof, p = 1e-4
    # the sampled rows are whole transitions (fields stay aligned)
    np.testing.assert_array_equal(batch.obs, np.asarray(buf.data.obs)[ids])
    np.testing.assert_array_equal(batch.action, np.asarray(buf.data.action)[ids])
    full = dqn.buffer_add(dqn.buffer_init(8), _transitions(30))
    assert set(np.asarray(dqn.buffer_sample(jax.random.key(1), full, 2000).reward)) == set(
        range(22, 30)
    )


# ---------------------------------------------------------------------------------------------
# Update


def test_td_loss__numpy_oracle():
    cfg = SMALL
    state = dqn.train_init(jax.random.key(0), cfg)
    target = dqn.network_init(jax.random.key(1), cfg)
    batch = _transitions(16, seed=3)
    batch = batch._replace(done=jnp.asarray(np.arange(16) % 3 == 0, jnp.float32))
    loss, metrics = dqn.td_loss(state.params, target, batch, cfg.gamma)
    q = _np_q(state.params, batch.obs)[np.arange(16), np.asarray(batch.action)]
    y = np.asarray(batch.reward) + cfg.gamma * (1 - np.asarray(batch.done)) * _np_q(
        target, batch.next_obs
    ).max(1)
    np.testing.assert_allclose(float(loss), np.mean((q - y) ** 2), rtol=1e-4)
    np.testing.assert_allclose(float(metrics.target_mean), y.mean(), rtol=1e-4)


def test_update__jit_equals_nojit_and_lowers_loss_on_a_fixed_batch():
    cfg = SMALL
    state = dqn.train_init(jax.random.key(0), cfg)
    batch = _transitions(32, seed=5)._replace(reward=jnp.linspace(-1.0, 1.0, 32))
    jitted, _ = dqn.update(cfg, state, batch)
    with jax.disable_jit():
        plain, _ = dqn.update(cfg, state, batch)  # the same maths, op by op
    for a, b in zip(jax.tree.leaves(jitted), jax.tree.leaves(plain), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    losses = []
    for _ in range(30):
        state, metrics = dqn.update(cfg, state, batch)
        losses.append(float(metrics.loss))
    assert losses[-1] < 0.5 * losses[0]


def test_update__target_synced_every_target_sync_updates():
    cfg = SMALL.replace(target_sync=3)
    state = dqn.train_init(jax.random.key(0), cfg)
    batch = _transitions(32, seed=6)

    def same(a, b):
        return all(
            np.array_equal(x, y)
            for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
        )

    assert same(state.params, state.target_params)
    initial = state.params
    for n in range(1, 8):
        state, _ = dqn.update(cfg, state, batch)
        assert int(state.updates) == n
        if n % 3 == 0:
            assert same(state.target_params, state.params)
        else:
            assert not same(state.target_params, state.params)
        if n < 3:
            assert same(state.target_params, initial)


# ---------------------------------------------------------------------------------------------
# Epsilon


def test_epsilon__spec7_schedule():
    cfg = dqn.DQNConfig()
    assert dqn.decay_episodes(cfg, 1000) == 100 and dqn.decay_episodes(cfg, 500) == 50
    eps = np.asarray([float(dqn.epsilon(cfg, e, 1000)) for e in range(1000)])
    expected = np.maximum(1.0 - 0.95 * np.arange(1000) / 100, 0.05)
    np.testing.assert_allclose(eps, expected, atol=1e-6)
    assert eps[0] == 1.0 and eps[100] == pytest.approx(0.05) and eps[999] == pytest.approx(0.05)
    assert float(dqn.epsilon(cfg, 25, 500)) == pytest.approx(1.0 - 0.95 * 0.5)
    assert np.all(np.diff(eps) <= 0)
    # vectorised over episodes, and jittable
    np.testing.assert_allclose(dqn.epsilon(cfg, jnp.arange(1000), 1000), eps, atol=1e-6)
    np.testing.assert_allclose(
        jax.jit(functools.partial(dqn.epsilon, cfg, episodes=500))(jnp.asarray(10)),
        dqn.epsilon(cfg, 10, 500),
    )


def test_epsilon__the_exact_float32_schedule_of_the_shipped_training():
    # Exploration draws compare against these floats, so they are pinned: the sha256 of
    # epsilon(e) for e = 0..999 of 1,000 episodes as computed when the checkpoints were trained
    # (eps_start + (eps_end - eps_start) * clip(e / 100, 0, 1) in float32; its plateau is
    # 1 - float32(0.95), not float32(0.05) as optax.linear_schedule would give).
    eps = np.asarray(dqn.epsilon(dqn.DQNConfig(), jnp.arange(1000), 1000))
    assert eps.dtype == np.float32
    assert hashlib.sha256(eps.tobytes()).hexdigest() == (
        "43651c344352d5df539fcdccd824a773e3b9892410e0cab3dd3c82c849708109"
    )
    assert eps[-1] == np.float32(1) - np.float32(0.95) != np.float32(0.05)


def test_epsilon__tiny_runs_and_bad_episodes():
    cfg = dqn.DQNConfig()
    assert float(dqn.epsilon(cfg, 0, 4)) == pytest.approx(0.05)  # round(0.4) = 0: no decay
    with pytest.raises(ValueError, match="episodes"):
        dqn.epsilon(cfg, 0, 0)


# ---------------------------------------------------------------------------------------------
# Learning on a tiny fake environment (a contextual bandit through the driver's train_tick)
#
# State: counts (n_NS, n_EW) uniform on 0..20, the other four inputs 0; the next state is drawn
# afresh. The reward for serving a direction is -(count of the other direction) / 10, so the
# optimal action serves the larger count and Q*(s, a) = r(s, a) + gamma c with
# c = E[max_a r] / (1 - gamma), which checks the bootstrapped target as well.

N_SIMS = 4


def _bandit_obs(key):
    counts = jax.random.randint(key, (N_SIMS, 2), 0, 21).astype(jnp.float32)
    return jnp.concatenate([counts, jnp.zeros((N_SIMS, 4), jnp.float32)], axis=1)


def _bandit_reward(obs, action):
    red = jnp.where(action == 0, obs[:, 1], obs[:, 0])  # action 0 serves NS, EW waits
    return -red / 10.0


@functools.partial(jax.jit, static_argnums=(0, 2))
def _bandit_train(cfg, key, ticks):
    k_init, k_run = jax.random.split(key)
    learner = dqn.learner_init(k_init, cfg, N_SIMS)
    active = jnp.ones((N_SIMS,), bool)

    def tick(learner, k):
        k_obs, k_tick = jax.random.split(k)
        obs = _bandit_obs(k_obs)
        r = _bandit_reward(learner.prev_obs, learner.prev_action)
        learner, _, metrics = dqn.train_tick(cfg, k_tick, learner, obs, r, active, 0.3)
        return learner, metrics.n_updates

    learner, n_updates = jax.lax.scan(tick, learner, jax.random.split(k_run, ticks))
    return learner, n_updates


def test_train_tick__learns_the_optimal_action_and_q_values():
    learner, n_updates = _bandit_train(SMALL, jax.random.key(0), 500)
    # tick 0 stores nothing (no previous state), tick t stores 4; updates start at tick 8, when
    # the buffer first holds learning_starts = 32, then 4 per tick
    assert int(n_updates.sum()) == int(learner.train.updates) == 4 * (500 - 8)
    assert int(learner.buffer.size) == 4 * 499
    n = np.array([(a, b) for a in range(21) for b in range(21) if abs(a - b) >= 2], float)
    x = np.concatenate([n, np.zeros((len(n), 4))], axis=1)
    q = np.asarray(dqn.q_values(learner.train.params, jnp.asarray(x)))
    optimal = (n[:, 1] > n[:, 0]).astype(int)  # EW green when EW has more
    accuracy = np.mean(np.argmax(q, axis=1) == optimal)
    assert accuracy > 0.95, accuracy
    grid = np.arange(21)
    e_max_r = -np.mean(np.minimum.outer(grid, grid)) / 10.0
    c = e_max_r / (1 - SMALL.gamma)
    q_star = np.stack([-n[:, 1] / 10, -n[:, 0] / 10], axis=1) + SMALL.gamma * c
    assert np.mean(np.abs(q - q_star)) < 0.15, np.mean(np.abs(q - q_star))


def test_train_tick__same_seed_same_params_vmapped_seeds_differ():
    a, _ = _bandit_train(SMALL, jax.random.key(7), 40)
    b, _ = _bandit_train(SMALL, jax.random.key(7), 40)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)
    keys = jax.random.split(jax.random.key(8), 3)
    batched, _ = jax.vmap(lambda k: _bandit_train(SMALL, k, 40))(keys)
    w = np.asarray(batched.train.params["params"]["Dense_0"]["kernel"])
    assert w.shape == (3, 6, 32)
    assert not np.allclose(w[0], w[1]) and not np.allclose(w[1], w[2])
    # the batched run equals the loop of single runs
    single, _ = _bandit_train(SMALL, keys[1], 40)
    np.testing.assert_allclose(
        w[1], single.train.params["params"]["Dense_0"]["kernel"], rtol=1e-5, atol=1e-6
    )


def test_train_init__same_key_same_params_vmapped_keys_differ():
    a = dqn.train_init(jax.random.key(1), dqn.DQNConfig())
    b = dqn.train_init(jax.random.key(1), dqn.DQNConfig())
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)
    batch = jax.vmap(lambda k: dqn.train_init(k, SMALL))(jax.random.split(jax.random.key(2), 4))
    kernels = np.asarray(batch.params["params"]["Dense_1"]["kernel"])
    assert kernels.shape == (4, 32, 32)
    assert len({kernels[i].tobytes() for i in range(4)}) == 4


def test_train_tick__inactive_slots_store_and_update_nothing():
    learner = dqn.learner_init(jax.random.key(0), SMALL, 3)
    obs = jnp.ones((3, 6), jnp.float32)
    active = jnp.array([True, False, True])
    for i in range(3):
        learner, _, _ = dqn.train_tick(
            SMALL, jax.random.key(i), learner, obs * i, jnp.zeros(3), active, 0.5
        )
    assert int(learner.buffer.size) == 4  # two active sims x two ticks with a previous state
    np.testing.assert_array_equal(learner.has_prev, [True, False, True])
    np.testing.assert_array_equal(learner.prev_obs[1], np.zeros(6))
    learner = dqn.episode_reset(learner, jnp.array([True, False, False]))
    np.testing.assert_array_equal(learner.has_prev, [False, False, True])
    with pytest.raises(ValueError, match="obs_vec"):
        dqn.train_tick(SMALL, jax.random.key(0), learner, jnp.ones((2, 6)), jnp.zeros(3), active, 0)


def _counting_tick(learner, vec, rewards, terminal, active, *, per_decision):
    """`q_learning_tick` with an update that only counts and a policy that acts 1 everywhere."""

    def update(state, batch):
        one = jnp.ones((), jnp.float32)
        return state._replace(updates=state.updates + 1), dqn.UpdateMetrics(one, one, one)

    def policy(key, params, vec, eps):
        return jnp.ones(vec.shape[:-1], jnp.int32)

    return dqn.q_learning_tick(update, policy, jax.random.key(0), learner, vec, rewards,
                               terminal, active, 0.0, batch_size=2, learning_starts=1,
                               per_decision=per_decision)  # fmt: skip


def test_q_learning_tick__agents_rows_terminal_and_update_counts():
    # W = 2 simulations of K = 3 agents, O = 6: the stored rows are simulation-major, a terminal
    # tick marks its K rows done and ends the episode, and updates count decisions or transitions
    train = dqn.train_init(jax.random.key(0), SMALL)
    for per_decision, updates in ((True, 2), (False, 1)):
        learner = dqn.learner_state(train, dqn.buffer_init(50), (2, 3))
        vec = jnp.arange(36, dtype=jnp.float32).reshape(2, 3, 6)
        active = jnp.array([True, False])
        no = jnp.zeros(2, bool)
        rewards = jnp.arange(6, dtype=jnp.float32).reshape(2, 3)
        learner, actions, m = _counting_tick(learner, vec, rewards, no, active,
                                             per_decision=per_decision)  # fmt: skip
        assert actions.shape == (2, 3) and int(learner.buffer.size) == 0
        assert int(m.n_updates) == 0  # an empty buffer never updates
        np.testing.assert_array_equal(learner.has_prev, [True, False])
        np.testing.assert_array_equal(learner.prev_obs[0], vec[0])
        np.testing.assert_array_equal(learner.prev_obs[1], 0.0)
        both = jnp.array([True, True])
        learner, _, m = _counting_tick(learner, vec + 100, rewards, jnp.array([True, False]), both,
                                       per_decision=per_decision)  # fmt: skip
        data = learner.buffer.data
        assert int(learner.buffer.size) == 3  # only simulation 0 had a previous tick
        np.testing.assert_array_equal(data.obs[:3], vec[0])
        np.testing.assert_array_equal(data.next_obs[:3], vec[0] + 100)
        np.testing.assert_array_equal(data.reward[:3], rewards[0])
        np.testing.assert_array_equal(data.done[:3], 1.0)
        np.testing.assert_array_equal(data.action[:3], 1)
        np.testing.assert_array_equal(learner.has_prev, [False, True])  # 0 ended, 1 began
        # per decision: both active simulations update; per transition: the one that stored
        assert int(m.n_updates) == updates
