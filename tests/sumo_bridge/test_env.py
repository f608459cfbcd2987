"""sumo_bridge.env on real SUMO, short episodes: PettingZoo's parallel and AEC API tests and
Gymnasium's check_env on four scenarios, seeded replays, per-light and padded spaces, the joint
Gymnasium form, the paper junction's noisy counts, bad input named. One environment per map is
shared by the module's tests (each test resets it); the tests that need options make their own."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test, parallel_api_test
from pettingzoo.utils.conversions import parallel_to_aec

from sumo_bridge.env import EnvError, SumoGymEnv, parallel_env

MAPS = ("resco/cologne1", "resco/cologne3", "resco/ingolstadt1", "paper")


@pytest.fixture(scope="module")
def envs():
    made = {}

    def get(name):
        if name not in made:
            made[name] = parallel_env(name, num_seconds=40)
        return made[name]

    yield get
    for env in made.values():
        env.close()


def _random_episode(env, seed):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out, rewards = [obs], []
    while env.agents:
        acts = {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}
        obs, rew, _, _, _ = env.step(acts)
        out.append(obs)
        rewards.append(rew)
    return out, rewards


@pytest.mark.filterwarnings("ignore::UserWarning:pettingzoo.test")  # its notes on mixed spaces
@pytest.mark.parametrize("name", MAPS)
def test_env__passes_pettingzoo_parallel_and_aec_api_tests(name, envs):
    env = envs(name)
    parallel_api_test(env, num_cycles=4)
    api_test(parallel_to_aec(env), num_cycles=4)


@pytest.mark.parametrize("name", ["resco/cologne1", "resco/ingolstadt1", "paper"])
def test_gym_env__passes_check_env(name, envs):
    check_env(SumoGymEnv(envs(name)), skip_render_check=True)


def test_parallel_env__reset_seed_replays_the_episode(envs):
    env = envs("resco/cologne3")
    first, r1 = _random_episode(env, 5)
    other, _ = _random_episode(env, 6)
    again, r2 = _random_episode(env, 5)
    assert len(first) == 5  # the observation at begin, then 40 s / 10 s decisions
    for a, b in zip(first, again, strict=True):
        assert all(np.array_equal(a[k], b[k]) for k in a)
    assert r1 == r2
    assert any(not np.array_equal(a[k], b[k]) for a, b in zip(first, other, strict=True) for k in a)


def test_parallel_env__spaces_are_per_light(envs):
    env = envs("resco/cologne3")
    obs, _ = env.reset(seed=1)
    for agent in env.possible_agents:
        assert env.observation_space(agent).contains(obs[agent])
    assert {env.action_space(a).n for a in env.possible_agents} == {3, 4}  # RESCO.md: 4, 4, 3


def test_parallel_env__bad_input_is_named(envs):
    with pytest.raises(EnvError, match="nowhere"):
        parallel_env("resco/nowhere")
    with pytest.raises(EnvError, match="unknown option 'delta'"):
        parallel_env("resco/cologne1", delta=5)
    with pytest.raises(EnvError, match="single_agent: use sumo_bridge"):
        parallel_env("resco/cologne1", single_agent=True)
    env = envs("resco/cologne1")
    env.reset(seed=0)
    agent = env.possible_agents[0]
    with pytest.raises(EnvError, match=rf"actions\['{agent}'\].*\[0, 4\)"):
        env.step({agent: 4})
    with pytest.raises(EnvError, match="no action for agent"):
        env.step({})
    with pytest.raises(EnvError, match="unknown agent"):
        env.observation_space("nope")
    while env.agents:
        env.step({a: 0 for a in env.agents})
    with pytest.raises(EnvError, match="after the episode ended"):
        env.step({agent: 0})


def test_gym_env__registered_id_of_several_lights_acts_jointly():
    env = gymnasium.make("aifjax-traffic/cologne3-v0", num_seconds=20).unwrapped
    try:
        assert env.action_space.shape == (3,) and set(env.observation_space) == set(env.agents)
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        with pytest.raises(EnvError, match="one green per light"):
            env.step([0, 0])
        obs, reward, _, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs) and not truncated
        assert reward == pytest.approx(sum(info["rewards"].values()))
    finally:
        env.close()


def test_parallel_env__padded_spaces_are_identical_with_masks():
    env = parallel_env("resco/cologne3", num_seconds=20, padded=True)
    try:
        obs, infos = env.reset(seed=1)
        first = env.possible_agents[0]
        for a in env.possible_agents:
            assert env.observation_space(a) == env.observation_space(first)
            assert env.action_space(a) == env.action_space(first)
            assert env.observation_space(a).contains(obs[a])
        masks = [infos[a]["action_mask"] for a in env.possible_agents]
        assert sorted(int(m.sum()) for m in masks) == [3, 4, 4]
        small = next(a for a, m in zip(env.possible_agents, masks, strict=True) if m.sum() == 3)
        with pytest.raises(EnvError, match=r"\[0, 3\)"):
            env.step({a: 3 for a in env.possible_agents})
        obs, *_ = env.step({a: 0 for a in env.possible_agents})
        assert obs[small][3] == 0.0  # the padded green of the one-hot
    finally:
        env.close()


def test_parallel_env__paper_junction_with_noisy_counts(envs):
    clean = envs("paper")
    noisy = parallel_env("paper", "S1", num_seconds=40)
    try:
        runs = []
        for env, seed in ((clean, 2), (noisy, 2), (noisy, 2)):
            obs, _ = env.reset(seed=seed)
            episode = [obs["center"]]
            while env.agents:
                obs, *_ = env.step({"center": len(episode) // 2 % 2})
                episode.append(obs["center"])
            runs.append(np.stack(episode))
    finally:
        noisy.close()
    c, n1, n2 = runs
    assert c.shape == (4, 7) and np.array_equal(n1, n2)  # first tick at 10 s, then every 10 s
    assert np.array_equal(c[:, :3], n1[:, :3])  # the same greens (one-hot) and min-green flag
    density_clean, density_noisy = c[:, 3:5], n1[:, 3:5]  # detected counts / capacity
    assert (density_noisy <= density_clean + 1e-7).all() and (density_noisy < density_clean).any()
