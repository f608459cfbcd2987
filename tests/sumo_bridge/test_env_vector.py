"""sumo_bridge.env.vector_env: N simulations in one pool equal N parallel_envs with the same seeds
and actions; next-step autoreset with seeds moving on by N; the Gymnasium form's spaces; the
"drq" observation equals what the sweep's "ippo"/"idqn" controllers compute from the driver's
lane arrays; errors; and no process left behind (real SUMO, short episodes)."""

import gymnasium
import numpy as np
import pytest

from sumo_bridge.env import EnvError, SumoVectorEnv, parallel_env, vector_env

DRQ = {"observation_fn": "drq", "reward_fn": "wait_norm"}


def _actions(rng, sizes, n):
    return (rng.random((n, len(sizes))) * sizes).astype(np.int64)


def test_vector_env__equals_parallel_envs_and_autoresets(no_orphans):
    steps = 5  # num_seconds 50 at 10 s decisions
    venv = vector_env("resco/cologne8", num_envs=2, multi_agent=True, num_seconds=50, **DRQ)
    try:
        agents = venv.possible_agents
        sizes = venv.action_sizes
        rng = np.random.default_rng(0)
        acts = [_actions(rng, sizes, 2) for _ in range(steps + 1)]
        obs0, info = venv.reset(seed=7)
        assert list(info["seed"]) == [7, 8]
        trace = [obs0]
        rewards = []
        for t in range(steps):
            obs, rew, term, trunc, _ = venv.step({a: acts[t][:, i] for i, a in enumerate(agents)})
            trace.append(obs)
            rewards.append(rew)
            assert not any(term[a].any() for a in agents)
            assert all(trunc[a].all() == (t == steps - 1) for a in agents)
        # next-step autoreset: actions ignored, the next episodes (seeds 9, 10), reward 0
        obs, rew, term, trunc, info = venv.step(
            {a: acts[steps][:, i] for i, a in enumerate(agents)}
        )
        assert list(info["seed"]) == [9, 10] and info["time"][0] == 25200.0
        assert all(not rew[a].any() and not trunc[a].any() for a in agents)
        # reset(seed=) replays: the first observation again
        again, _ = venv.reset(seed=7)
        for a in agents:
            np.testing.assert_array_equal(again[a], obs0[a])
    finally:
        venv.close()
    for row, seed in enumerate((7, 8)):  # each simulation is parallel_env's episode of its seed
        env = parallel_env("resco/cologne8", num_seconds=50, **DRQ)
        try:
            obs, _ = env.reset(seed=seed)
            for a in agents:
                np.testing.assert_array_equal(obs[a], trace[0][a][row])
            for t in range(steps):
                obs, rew, _, _, _ = env.step(
                    {a: int(acts[t][row, i]) for i, a in enumerate(agents)}
                )
                for a in agents:
                    np.testing.assert_array_equal(obs[a], trace[t + 1][a][row])
                    assert rew[a] == rewards[t][a][row]
        finally:
            env.close()


def test_vector_env__gymnasium_form_and_drq_matches_the_controllers(no_orphans):
    import jax

    from traffic_control.idqn import drq_norm
    from traffic_control.network import LaneObs, plan_arrays

    venv = vector_env("resco/cologne8", num_envs=2, num_seconds=30, padded=True, **DRQ)
    try:
        assert isinstance(venv, SumoVectorEnv) and isinstance(venv, gymnasium.vector.VectorEnv)
        assert venv.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
        obs, info = venv.reset(seed=3)
        assert venv.observation_space.contains(obs)
        assert info["action_mask"].shape == (8, int(venv.action_sizes.max()))
        act = venv.action_space.sample()
        act = np.minimum(act, venv.action_sizes - 1)  # padded spaces: stay in each light's greens
        obs, reward, term, trunc, info = venv.step(act)
        assert reward.shape == (2,) and term.shape == trunc.shape == (2,)
        np.testing.assert_allclose(reward, np.sum(list(info["rewards"].values()), axis=0))
        # the drq rows equal idqn.drq_norm of the tick's lane arrays (what the driver feeds)
        core = venv._env._core
        plans = plan_arrays(core.pool.plans)
        ticks = core.prev
        for b in range(2):
            for light, agent in enumerate(venv.agents):
                t = ticks[b][light]
                n = len(t.info.lanes)
                pad = plans.lane_mask.shape[1]
                lane = {f: np.pad(getattr(t, f), (0, pad - n)) for f in
                        ("count", "queue", "approach", "wait", "speed", "bus")}  # fmt: skip
                lo = LaneObs(phase=np.int32(t.green), out_queue=np.zeros(1, np.int32), **lane)
                want = drq_norm(lo, plans.lane_mask[light])
                np.testing.assert_allclose(obs[agent][b], np.asarray(want), rtol=1e-6)
        del jax
    finally:
        venv.close()


def test_vector_env__errors_name_what_is_wrong(no_orphans):
    with pytest.raises(EnvError, match="num_envs"):
        vector_env("resco/cologne1", num_envs=0)
    with pytest.raises(EnvError, match="unknown option"):
        vector_env("resco/cologne1", num_envs=1, delta=5)
    venv = vector_env("resco/cologne1", num_envs=2, num_seconds=30)
    pids = venv._env._core.pool.worker_pids()
    try:
        with pytest.raises(EnvError, match="before reset"):
            venv.step(np.zeros(2, np.int64))
        venv.reset(seed=1)
        with pytest.raises(EnvError, match=r"expected shape \(2,\)"):
            venv.step(np.zeros((3,), np.int64))
        with pytest.raises(EnvError, match=r"\[1\]: expected an int in \[0, 4\)"):
            venv.step(np.array([0, 4]))
        venv.step(np.array([0, 3]))  # still usable after a refused step
    finally:
        venv.close()
    assert all(p is None or not _alive(p) for p in pids)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/status") as f:
            return "zombie" not in f.read()
    except FileNotFoundError:
        return False
