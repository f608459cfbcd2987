"""sumo_bridge.env's processes and files: close() and garbage collection leave no worker and no
temporary folder; a worker that dies is replaced and its episode replayed once (the same
observations), a second death is an EnvError; the sensor channel (S1-S4) is drawn in the main
process (the workers never import JAX), seeded by the reset's seed."""

import gc
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from sumo_bridge.env import EnvError, parallel_env
from tests.sumo_bridge.conftest import children


def _steps(env, n, action=1):
    out = []
    for _ in range(n):
        obs, *_ = env.step({a: action % env.action_space(a).n for a in env.agents})
        out.append(obs)
    return out


def _kill_worker(pid):
    """SIGKILL a worker and the run's child it forked, and wait until both are gone (the child
    would otherwise answer a tick sent before its death signal lands)."""
    victims = [pid, *_children_of(pid)]
    for p in victims:
        os.kill(p, signal.SIGKILL)
    deadline = time.monotonic() + 10
    while any(os.path.exists(f"/proc/{p}") and _state(p) != "Z" for p in victims):
        assert time.monotonic() < deadline, "the killed worker did not die"
        time.sleep(0.01)


def _children_of(pid):
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry))
    return out


def _state(pid):
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "Z"


def test_close_and_gc__leave_no_process_and_no_folder(no_orphans):
    before = children()
    env = parallel_env("resco/cologne1", num_seconds=40)
    env.reset(seed=1)
    _steps(env, 2)
    root = env._episode.pool.out_root
    assert os.path.isdir(root) and children() - before
    env.close()
    env.close()  # idempotent
    assert not os.path.exists(root) and children() == before
    with pytest.raises(EnvError, match="closed"):
        env.reset(seed=0)
    env = parallel_env("resco/cologne1", num_seconds=40)
    env.reset(seed=1)
    root = env._episode.pool.out_root
    del env
    gc.collect()
    assert not os.path.exists(root) and children() == before


def test_dead_worker__replayed_once_then_named(no_orphans):
    env = parallel_env("resco/cologne1", num_seconds=100)
    try:
        env.reset(seed=4)
        clean = _steps(env, 6)
        env.reset(seed=4)
        got = _steps(env, 3)
        pool = env._episode.pool
        _kill_worker(pool.worker_pids()[0])
        got += _steps(env, 3)  # the pool replays the run on a fresh worker
        for a, b in zip(got, clean, strict=True):
            assert all(np.array_equal(a[k], b[k]) for k in a)
        assert len(pool.errors) == 1
        _kill_worker(pool.worker_pids()[0])
        with pytest.raises(EnvError, match=r"seed 4.*failed twice"):
            _steps(env, 1)
        env.reset(seed=5)  # a fresh worker serves the next episode
        _steps(env, 1)
    finally:
        env.close()


def test_disturbances__noisy_counts_replay_by_seed_and_workers_import_no_jax(no_orphans):
    clean = parallel_env("resco/cologne1", "S0", num_seconds=200, observation_fn="drq")
    noisy = parallel_env("resco/cologne1", "S2", num_seconds=200, observation_fn="drq")
    try:
        runs = []
        for env, seed in ((clean, 3), (noisy, 3), (noisy, 3), (noisy, 4)):
            env.reset(seed=seed)
            runs.append(_steps(env, 12, action=0))
        noisy._episode._finish()
        (probe,) = noisy._episode.pool.probe_workers()  # JAX draws here, never in a worker
        assert not any(m == "jax" or m.startswith("jax.") for m in probe["modules"])
    finally:
        clean.close()
        noisy.close()
    c, n1, n2, n3 = runs
    same = all(np.array_equal(a[k], b[k]) for a, b in zip(n1, n2, strict=True) for k in a)
    assert same  # the sensor's keys derive from the reset's seed
    # queue (column 3) and approach (column 1) are thinned: never above the clean counts
    stacked = [(np.stack([s[k] for s in c]), np.stack([s[k] for s in n1])) for k in c[0]]
    assert all((nz[..., [1, 3]] <= cl[..., [1, 3]] + 1e-7).all() for cl, nz in stacked)
    assert any((nz[..., [1, 3]] < cl[..., [1, 3]] - 1e-7).any() for cl, nz in stacked)
    assert any(not np.array_equal(a[k], b[k]) for a, b in zip(n1, n3, strict=True) for k in a)
