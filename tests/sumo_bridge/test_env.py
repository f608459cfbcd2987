"""sumo_bridge.env: the PettingZoo parallel environment on RESCO's maps (real SUMO, short
episodes), its seeding, its errors, and that it leaves no process or folder behind."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test

from sumo_bridge.env import EnvError, gym_env, parallel_env
from sumo_bridge.env import env as aec_env


def _random_episode(env, seed, steps=None):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rewards = []
    while env.agents and (steps is None or len(out) <= steps):
        acts = {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}
        obs, rew, _, _, _ = env.step(acts)
        out.append(obs)
        rewards.append(rew)
    return out, rewards


@pytest.mark.parametrize("name", ["resco/cologne1", "resco/cologne3", "resco/ingolstadt1"])
def test_parallel_env__passes_pettingzoo_api_test(name, no_orphans):
    env = parallel_env(name, num_seconds=60)
    try:
        parallel_api_test(env, num_cycles=10)
    finally:
        env.close()


def test_parallel_env__reset_seed_replays_the_episode(no_orphans):
    env = parallel_env("resco/cologne8", num_seconds=150)
    try:
        first, r1 = _random_episode(env, 5)
        other, _ = _random_episode(env, 6)
        again, r2 = _random_episode(env, 5)
    finally:
        env.close()
    assert len(first) == 16  # the observation at begin, then 150 s / 10 s decisions
    for a, b in zip(first, again, strict=True):
        assert all(np.array_equal(a[k], b[k]) for k in a)
    assert r1 == r2
    assert any(not np.array_equal(a[k], b[k]) for a, b in zip(first, other, strict=True) for k in a)


def test_parallel_env__spaces_are_per_light(no_orphans):
    env = parallel_env("resco/cologne3", num_seconds=30)
    try:
        obs, _ = env.reset(seed=1)
        for agent in env.possible_agents:
            assert env.observation_space(agent).contains(obs[agent])
        sizes = {env.action_space(a).n for a in env.possible_agents}
        assert sizes == {3, 4}  # RESCO.md: two lights with 4 greens, one with 3
    finally:
        env.close()


def test_parallel_env__bad_input_is_named(no_orphans):
    with pytest.raises(EnvError, match="nowhere"):
        parallel_env("resco/nowhere")
    with pytest.raises(EnvError, match="unknown option 'delta'"):
        parallel_env("resco/cologne1", delta=5)
    env = parallel_env("resco/cologne1", num_seconds=20)
    try:
        with pytest.raises(EnvError, match="before reset"):
            env.step({a: 0 for a in env.possible_agents})
        env.reset(seed=0)
        agent = env.possible_agents[0]
        with pytest.raises(EnvError, match=rf"actions\['{agent}'\].*\[0, 4\)"):
            env.step({agent: 4})
        with pytest.raises(EnvError, match="unknown agent"):
            env.observation_space("nope")
        while env.agents:
            env.step({a: 0 for a in env.agents})
        with pytest.raises(EnvError, match="after the episode ended"):
            env.step({agent: 0})
    finally:
        env.close()


@pytest.mark.filterwarnings("ignore::UserWarning:pettingzoo.test")  # its notes on mixed spaces
def test_env__aec_form_passes_pettingzoo_api_test(no_orphans):
    env = aec_env("resco/cologne3", num_seconds=60)
    try:
        api_test(env, num_cycles=10)
    finally:
        env.close()


@pytest.mark.parametrize("name", ["cologne1", "cologne3"])
def test_gym_env__registered_ids_pass_check_env(name, no_orphans):
    env = gymnasium.make(f"aifjax-traffic/{name}-v0", num_seconds=60)
    try:
        check_env(env.unwrapped)
        obs, _ = env.reset(seed=2)
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs) and isinstance(reward, float)
        assert not terminated and not truncated
    finally:
        env.close()


def test_gym_env__joint_actions_are_checked(no_orphans):
    env = gym_env("resco/cologne3", num_seconds=20)
    try:
        env.reset(seed=0)
        with pytest.raises(EnvError, match="one green per light"):
            env.step([0, 0])
    finally:
        env.close()


def test_parallel_env__padded_spaces_are_identical_with_masks(no_orphans):
    env = parallel_env("resco/cologne3", num_seconds=30, padded=True)
    try:
        obs, infos = env.reset(seed=1)
        first = env.possible_agents[0]
        for a in env.possible_agents:
            assert env.observation_space(a) == env.observation_space(first)
            assert env.action_space(a) == env.action_space(first)
        masks = [infos[a]["action_mask"] for a in env.possible_agents]
        assert sorted(int(m.sum()) for m in masks) == [3, 4, 4]
        for a in env.possible_agents:
            assert env.observation_space(a).contains(obs[a])
        small = next(a for a, m in zip(env.possible_agents, masks, strict=True) if m.sum() == 3)
        with pytest.raises(EnvError, match=r"\[0, 3\)"):
            env.step({a: 3 for a in env.possible_agents})
        obs, *_ = env.step({a: 0 for a in env.possible_agents})
        assert obs[small][3] == 0.0  # the padded green of the one-hot
    finally:
        env.close()


def test_parallel_env__paper_junction_with_noisy_counts(no_orphans):
    clean = parallel_env("paper", num_seconds=150)
    noisy = parallel_env("paper", "S1", num_seconds=150)
    try:
        parallel_api_test(clean, num_cycles=5)
        runs = []
        for env, seed in ((clean, 2), (noisy, 2), (noisy, 2)):
            obs, _ = env.reset(seed=seed)
            episode = [obs["center"]]
            while env.agents:
                obs, *_ = env.step({"center": len(episode) // 4 % 2})
                episode.append(obs["center"])
            runs.append(np.stack(episode))
    finally:
        clean.close()
        noisy.close()
    c, n1, n2 = runs
    assert c.shape == (15, 7) and np.array_equal(n1, n2)  # first tick at 10 s, then every 10 s
    assert np.array_equal(c[:, :3], n1[:, :3])  # the same greens (one-hot) and min-green flag
    density_clean, density_noisy = c[:, 3:5], n1[:, 3:5]  # detected counts / capacity
    assert (density_noisy <= density_clean + 1e-7).all() and (density_noisy < density_clean).any()
