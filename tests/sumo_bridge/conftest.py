"""Shared by the bridge tests that start worker processes: the paper scenario, two policies
(switch every third tick; leave SUMO's program running), the session's pools, and the check that
no worker process outlives a test (the session pools' workers aside)."""

import contextlib
import inspect
import multiprocessing
import os
from pathlib import Path

import numpy as np
import pytest

from sumo_bridge import SumoPool, TickBatch, action_phases, load_scenario

PAPER = load_scenario("paper")


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper")


def alternate(batch: TickBatch):
    """Switch every 3rd tick: deterministic, exercises setPhase."""
    return action_phases(PAPER, (batch.tick // 3) % 2)


def leave_light(batch: TickBatch):
    """-1 for every row: SUMO's own program runs, as in the bare runs."""
    return np.full((len(batch.done), 1), -1)


def children() -> set[int]:
    """Live child processes of this process, except multiprocessing's resource tracker."""
    me, out = os.getpid(), set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        state, ppid = fields[0], int(fields[1])
        if ppid == me and state != "Z" and b"resource_tracker" not in cmdline:
            out.add(int(entry.name))
    return out


# The settings a pool takes besides its scenario and workers, and their defaults; set on the
# session pool at each use (the rest, spin_s and cache_dir, are the defaults').
_SETTINGS = {
    name: p.default
    for name, p in inspect.signature(SumoPool).parameters.items()
    if p.kind is p.KEYWORD_ONLY or name == "timeout_s"
    if name not in ("spin_s", "cache_dir")
}
_POOLS: dict[int, SumoPool] = {}  # by number of workers


def _session_workers() -> set[int]:
    return {pid for pool in _POOLS.values() for pid in pool.worker_pids() if pid is not None}


@pytest.fixture(scope="session")
def _session_pools():
    yield _POOLS
    for pool in _POOLS.values():
        pool.close()
    _POOLS.clear()


@pytest.fixture
def shared_pool(_session_pools):
    """`shared_pool(scenario, workers, **settings)`: a context like `SumoPool(scenario, workers,
    **settings)` on the session's pool of that many workers, which it leaves open. For the tests
    that neither break nor count its workers nor read its errors of earlier tests: each run is a
    fresh child of its worker, so a seed gives the same run whatever the pool ran before. A pool
    left with live runs is replaced at its next use."""

    @contextlib.contextmanager
    def use(scenario, workers=2, **settings):
        unknown = set(settings) - set(_SETTINGS)
        if unknown:
            raise TypeError(f"shared_pool: not a pool setting: {sorted(unknown)}")
        pool = _session_pools.get(workers)
        if pool is not None:
            try:
                pool.set_scenario(scenario)
            except RuntimeError:  # runs left live by the last test
                pool.close()
                pool = None
        if pool is None:
            pool = _session_pools[workers] = SumoPool(scenario, workers)
        for name, default in _SETTINGS.items():
            assert hasattr(pool, name), f"shared_pool: SumoPool has no attribute {name!r}"
            setattr(pool, name, settings.get(name, default))
        pool.timeout_s = float(pool.timeout_s)
        pool.errors.clear()
        yield pool

    return use


@pytest.fixture
def no_orphans():
    before = children() | _session_workers()
    yield
    shared = _session_workers()
    assert all(not p.is_alive() or p.pid in shared for p in multiprocessing.active_children())
    assert children() - before - shared == set()
