"""Bridge overhead: bare SUMO stepping vs the supervised pool with full per-tick measurement.

Both halves run the scenario's seeds in the same W spawned worker processes. Bare
(sumo_bridge.floors.bare_runs): each run steps to the end with the static program, no
measurement, the same SUMO outputs as the bridge (tripinfo with the emissions device,
statistics), each seed handed to whichever worker is free. Bridge: `run_batch` with the full
per-tick measurement (SPEC 4; a network's RESCO measures, sumo_bridge.measure) and the
trip-level summary, and a controller that always answers -1 with the lights left to SUMO's
programs (a network: light policy "program"), so the traffic is the same in both (checked: equal
end times; a network's runs end at its `end`). A
third half, bare SUMO with no outputs at all ("plain"), shows what the trip-level truth costs.
The halves alternate `repeats` times; the figure is the ratio of the fastest repeats
(interference from other processes only adds time); medians and CPU times (parent + workers, from
/proc, robust to a loaded machine) come with it.

`floor` adds the relay and echo floors (sumo_bridge.floors), both in the bridge's W workers,
checked to run the same traffic (the relay floor: one round trip per bridge tick; the echo
floor: the bridge's summaries, one answer per tick). `bare_workers` times the bare halves in a
separate pool of that many workers.
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from contextlib import ExitStack
from typing import Any

import numpy as np

from sumo_bridge import Scenario, SumoPool, TickBatch, run_batch, sumo_version
from sumo_bridge.floors import bare_runs, echo_runs, relay_runs

_LEAVE: dict[tuple[int, ...], np.ndarray] = {}


class Mismatch(RuntimeError):
    """Two halves did not run the same traffic: their timings would compare different work."""


def leave_light(batch: TickBatch) -> np.ndarray:
    """The controller: always -1 (SUMO's own program runs); one constant array per shape,
    (B, L)."""
    shape = batch.phase.shape
    if shape not in _LEAVE:
        _LEAVE[shape] = np.full(shape, -1, dtype=np.int32)
    return _LEAVE[shape]


def _stat(pid: int | str) -> list[str]:
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()


def cpu_s(pids: list[int | None]) -> float:
    """CPU time (user + system) of this process and the given worker processes with their runs'
    forked children: the ones reaped (cutime, cstime) and the ones still alive, s."""
    tick = os.sysconf("SC_CLK_TCK")
    total = time.process_time()
    for pid in pids:
        total += sum(int(x) for x in _stat(pid)[11:15]) / tick  # utime stime cutime cstime
        try:
            with open(f"/proc/{pid}/task/{pid}/children") as f:
                children = f.read().split()
        except OSError:
            children = []
        for child in children:
            try:
                total += sum(int(x) for x in _stat(child)[11:13]) / tick
            except OSError:  # reaped meanwhile: counted in the worker's cutime from now on
                pass
    return total


class Timer:
    """Wall and CPU time of one half (the pool's workers must not change while it runs)."""

    def __init__(self, pool: SumoPool):
        self.pool = pool

    def __enter__(self) -> Timer:
        self.pids = self.pool.worker_pids()
        self.wall, self.cpu = time.perf_counter(), cpu_s(self.pids)
        return self

    def __exit__(self, *exc: Any) -> None:
        self.wall = time.perf_counter() - self.wall
        self.cpu = cpu_s(self.pids) - self.cpu
        if self.pool.worker_pids() != self.pids:
            raise RuntimeError("a worker was replaced during the benchmark; timings are void")


def overhead(
    scenario: Scenario,
    seeds: list[int],
    *,
    workers: int = 2,
    repeats: int = 3,
    min_ready: int | None = 1,
    spin_s: float | None = None,
    measure_mode: str = "edge",
    floor: bool = False,
    bare_workers: int | None = None,
) -> dict[str, Any]:
    """The halves timed `repeats` times, alternating; the figures (s, ratios) and the setting.

    Raises `Mismatch` if the halves ran different traffic."""
    halves = ("bare", "bridge", "plain", *(("relay", "echo") if floor else ()))
    wall: dict[str, list[float]] = {k: [] for k in halves}
    cpu: dict[str, list[float]] = {k: [] for k in halves}
    bare_workers = bare_workers or workers

    def make_pool(n: int) -> SumoPool:
        return SumoPool(
            scenario, workers=n, timeout_s=120, measure_mode=measure_mode, spin_s=spin_s
        )

    def timed(half: str, on: SumoPool, run: Callable[[], Any]) -> Any:
        """run(), timed as one repeat of `half` on the workers of pool `on`."""
        with Timer(on) as t:
            result = run()
        wall[half].append(t.wall)
        cpu[half].append(t.cpu)
        return result

    with ExitStack() as stack:
        pool = bare_pool = stack.enter_context(make_pool(workers))
        if bare_workers != workers:
            bare_pool = stack.enter_context(make_pool(bare_workers))
            bare_runs(bare_pool, seeds[:bare_workers])
        bare_runs(pool, seeds[:workers])  # warm-up: workers imported libsumo, files cached
        light = pool.program_light  # the lights left to SUMO's programs
        for _ in range(repeats):
            bare = timed("bare", bare_pool, lambda: bare_runs(bare_pool, seeds))
            results = timed(
                "bridge",
                pool,
                lambda: run_batch(
                    scenario, seeds, leave_light, pool=pool, min_ready=min_ready, **light
                ),
            )
            timed("plain", bare_pool, lambda: bare_runs(bare_pool, seeds, trip_outputs=False))
            if floor:  # both in the bridge's workers
                relayed, trips = timed("relay", pool, lambda: relay_runs(pool, seeds))
                if relayed != bare:
                    raise Mismatch(f"relay floor: traffic differs ({relayed} vs {bare})")
                echoed, records = timed("echo", pool, lambda: echo_runs(pool, seeds))
    ends_bare = [end for _, end in bare]
    ends_bridge = [r.summary.end_time for r in results]
    if ends_bare != ends_bridge:
        raise Mismatch(f"traffic differs: bare end times {ends_bare} vs bridge {ends_bridge}")
    ticks = sum(r.summary.n_ticks for r in results)
    # a network run's first record is the observation at begin, before any step
    first = len(results) if scenario.is_network else 0
    if floor:
        if trips != ticks - first:
            raise Mismatch(f"relay floor: {trips} round trips for the bridge's {ticks} ticks")
        if echoed != [r.summary for r in results]:
            raise Mismatch("echo floor: the runs' summaries differ from the bridge's")
        if records != ticks:
            raise Mismatch(f"echo floor: {records} records answered for the bridge's {ticks} ticks")
    best = {k: min(v) for k, v in wall.items()}
    med = {k: statistics.median(v) for k, v in wall.items()}
    best_cpu = {k: min(v) for k, v in cpu.items()}
    floors = (
        {
            "round_trips": trips,
            "relay_s": best["relay"],
            "floor_ratio": best["relay"] / best["bare"],
            "echo_s": best["echo"],
            "echo_floor_ratio": best["echo"] / best["bare"],
        }
        if floor
        else {}
    )
    return {
        "bare_s": best["bare"],
        "bridge_s": best["bridge"],
        "ratio": best["bridge"] / best["bare"],
        "estimator": f"fastest of {repeats} alternating repeats",
        "ratio_median": med["bridge"] / med["bare"],
        "bare_plain_s": best["plain"],
        "ratio_vs_plain": best["bridge"] / best["plain"],
        "cpu_ratio": best_cpu["bridge"] / best_cpu["bare"],
        "cpu_ratio_vs_plain": best_cpu["bridge"] / best_cpu["plain"],
        **floors,
        "wall_s": wall,
        "cpu_s": cpu,
        "measure_mode": measure_mode,
        "seeds": len(seeds),
        "workers": workers,
        "bare_workers": bare_workers,
        "scenario": scenario.label,
        "ticks": ticks,
        "lights": 1 if scenario.signals is None else len(pool.plans or ()),
        "sumo_version": sumo_version(),
        "machine": f"{platform.machine()} {os.cpu_count()} cpus, {platform.platform()}",
        "load_average_1min": os.getloadavg()[0],
        "python": sys.version.split()[0],
    }
