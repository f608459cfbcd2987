"""Bridge overhead: bare SUMO stepping vs the supervised pool with full per-tick measurement.

    python -m benchmarks.bridge_overhead [--seeds 8] [--workers 2] [--repeats 3] [--json PATH]
        [--floor] [--bare-workers B]

Both halves run the paper scenario's seeds in the same W spawned worker processes. Bare: each run
steps to the end with the static program, no measurement, the same SUMO outputs as the bridge
(tripinfo with the emissions device, statistics), each seed handed to whichever worker is free.
Bridge: `run_batch` in lockstep chunks of W with the full per-tick measurement (SPEC 4) and the
trip-level summary, and a controller that always answers -1 (leave SUMO's program running), so the
traffic is the same in both (checked: equal end times). A third half, bare SUMO with no outputs at
all, shows what the trip-level truth costs. The halves alternate `--repeats` times; the figure is
the ratio of the fastest repeats (interference from other processes only adds time); medians and
CPU times (parent + workers, from /proc, robust to a loaded machine) are printed and in the JSON.
Last line: `overhead: R`.

`--floor` adds two floors, both in the bridge's W workers with a trivial parent loop. The relay
floor: bare stepping, but at each decision tick the worker sends a tick frame and waits for the one
the loop sends straight back (the bridge's pipe round trip, with no measurement, batch or policy);
`floor: R` is its ratio to bare. The echo floor: the bridge's own worker path (full measurement,
records, the trip-level summary) with each record answered at once, unread (no batch, no policy,
no supervision); `echo floor: R`. The bridge can only cost more than the echo floor.
`--bare-workers B` times the bare halves in a separate pool of B workers (the sweep's
`timing.json` compares a sweep of many workers with bare SUMO in one worker per core).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from sumo_bridge import SumoPool, load_scenario, run_batch, sumo_version
from sumo_bridge.floors import bare_runs, echo_runs, relay_runs

_LEAVE: dict[int, np.ndarray] = {}


def _leave_light(batch):
    """The controller: always -1 (SUMO's own program runs); one constant array per batch size."""
    b = batch.done.shape[0]
    if b not in _LEAVE:
        _LEAVE[b] = np.full(b, -1, dtype=np.int32)
    return _LEAVE[b]


def _cpu_s(pids) -> float:
    """CPU time (user + system) of this process and the given worker processes, s."""
    tick = os.sysconf("SC_CLK_TCK")
    total = time.process_time()
    for pid in pids:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        total += (int(fields[11]) + int(fields[12])) / tick
    return total


class _Timer:
    """Wall and CPU time of one half (the pool's workers must not change while it runs)."""

    def __init__(self, pool: SumoPool):
        self.pool = pool

    def __enter__(self) -> _Timer:
        self.pids = self.pool.worker_pids()
        self.wall, self.cpu = time.perf_counter(), _cpu_s(self.pids)
        return self

    def __exit__(self, *exc) -> None:
        self.wall = time.perf_counter() - self.wall
        self.cpu = _cpu_s(self.pids) - self.cpu
        if self.pool.worker_pids() != self.pids:
            raise RuntimeError("a worker was replaced during the benchmark; timings are void")


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--seeds", type=int, default=8, help="number of seeds N (1..N)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes W")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=None, help="write the figures to this path")
    ap.add_argument(
        "--min-ready",
        type=int,
        default=1,
        help="SumoPool.tick streaming: answer each row as soon as it reports (0: lockstep)",
    )
    ap.add_argument(
        "--spin-us",
        type=float,
        default=None,
        help="SumoPool spin_s in microseconds (default: the pool's)",
    )
    ap.add_argument(
        "--measure-mode", default="edge", choices=("ordered", "edge"), help="see RunConfig"
    )
    ap.add_argument(
        "--floor", action="store_true", help="also time the relay and echo floors (see above)"
    )
    ap.add_argument(
        "--bare-workers", type=int, default=None, help="workers of the bare halves (default W)"
    )
    args = ap.parse_args(argv)
    for name in ("seeds", "workers", "repeats", "bare_workers"):
        value = getattr(args, name)
        if value is not None and value < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {value}")
    scenario = load_scenario(args.scenario)
    ready = args.min_ready or None
    seeds = list(range(1, args.seeds + 1))
    halves = ("bare", "bridge", "plain", *(("relay", "echo") if args.floor else ()))
    wall: dict[str, list[float]] = {k: [] for k in halves}
    cpu: dict[str, list[float]] = {k: [] for k in halves}
    bare_workers = args.bare_workers or args.workers
    spin_s = None if args.spin_us is None else args.spin_us * 1e-6

    def make_pool(workers: int) -> SumoPool:
        return SumoPool(
            scenario, workers=workers, timeout_s=120, measure_mode=args.measure_mode, spin_s=spin_s
        )

    def timed(half: str, on: SumoPool, run: Callable[[], Any]) -> Any:
        """run(), timed as one repeat of `half` on the workers of pool `on`."""
        with _Timer(on) as t:
            result = run()
        wall[half].append(t.wall)
        cpu[half].append(t.cpu)
        return result

    with contextlib.ExitStack() as stack:
        pool = stack.enter_context(make_pool(args.workers))
        bare_pool = pool
        if bare_workers != args.workers:
            bare_pool = stack.enter_context(make_pool(bare_workers))
            bare_runs(bare_pool, seeds[:bare_workers])
        bare_runs(pool, seeds[: args.workers])  # warm-up: workers imported libsumo, files cached
        for _ in range(args.repeats):
            bare = timed("bare", bare_pool, lambda: bare_runs(bare_pool, seeds))
            results = timed(
                "bridge",
                pool,
                lambda: run_batch(
                    scenario, seeds, _leave_light, pool=pool, initial_phase=None, min_ready=ready
                ),
            )
            timed("plain", bare_pool, lambda: bare_runs(bare_pool, seeds, trip_outputs=False))
            if args.floor:  # both in the bridge's workers
                relayed, trips = timed("relay", pool, lambda: relay_runs(pool, seeds))
                if relayed != bare:
                    raise SystemExit(f"relay floor: traffic differs ({relayed} vs {bare})")
                echoed, records = timed("echo", pool, lambda: echo_runs(pool, seeds))
    ends_bare = [end for _, end in bare]
    ends_bridge = [r.summary.end_time for r in results]
    if ends_bare != ends_bridge:
        raise SystemExit(f"traffic differs: bare end times {ends_bare} vs bridge {ends_bridge}")
    ticks = sum(r.summary.n_ticks for r in results)
    if args.floor:
        if trips != ticks:
            raise SystemExit(f"relay floor: {trips} round trips for the bridge's {ticks} ticks")
        if echoed != [r.summary for r in results]:
            raise SystemExit("echo floor: the runs' summaries differ from the bridge's")
        if records != ticks:
            raise SystemExit(
                f"echo floor: {records} records answered for the bridge's {ticks} ticks"
            )
    best = {k: min(v) for k, v in wall.items()}
    med = {k: statistics.median(v) for k, v in wall.items()}
    best_cpu = {k: min(v) for k, v in cpu.items()}
    out = {
        "bare_s": best["bare"],
        "bridge_s": best["bridge"],
        "ratio": best["bridge"] / best["bare"],
        "estimator": f"fastest of {args.repeats} alternating repeats",
        "ratio_median": med["bridge"] / med["bare"],
        "bare_plain_s": best["plain"],
        "ratio_vs_plain": best["bridge"] / best["plain"],
        "cpu_ratio": best_cpu["bridge"] / best_cpu["bare"],
        "cpu_ratio_vs_plain": best_cpu["bridge"] / best_cpu["plain"],
        **(
            {
                "relay_s": best["relay"],
                "floor_ratio": best["relay"] / best["bare"],
                "echo_s": best["echo"],
                "echo_floor_ratio": best["echo"] / best["bare"],
            }
            if args.floor
            else {}
        ),
        "wall_s": wall,
        "cpu_s": cpu,
        "measure_mode": args.measure_mode,
        "seeds": args.seeds,
        "workers": args.workers,
        "bare_workers": bare_workers,
        "scenario": scenario.label,
        "ticks": ticks,
        "sumo_version": sumo_version(),
        "machine": f"{platform.machine()} {os.cpu_count()} cpus, {platform.platform()}",
        "load_average_1min": os.getloadavg()[0],
        "python": sys.version.split()[0],
    }
    print(
        f"bridge_overhead: scenario {out['scenario']}, N = {args.seeds} seeds, W = {args.workers} "
        f"workers (bare: {bare_workers}), {args.measure_mode} measurement, fastest of "
        f"{args.repeats} repeats, "
        f"SUMO {out['sumo_version']}, {out['machine']}, load {out['load_average_1min']:.2f}"
    )
    print(f"bare SUMO, same outputs (tripinfo+emissions, statistics): {best['bare']:.3f} s")
    print(f"bare SUMO, no outputs: {best['plain']:.3f} s")
    print(f"bridge (pool, full measurement, {ticks} ticks): {best['bridge']:.3f} s")
    print(
        f"ratios: bridge/bare median {out['ratio_median']:.3f}, bridge/no-outputs "
        f"{out['ratio_vs_plain']:.3f}; CPU time bridge/bare {out['cpu_ratio']:.3f}, "
        f"bridge/no-outputs {out['cpu_ratio_vs_plain']:.3f}"
    )
    if args.floor:
        print(
            f"relay floor (bare SUMO + a pipe round trip per tick, {ticks} round trips, trivial "
            f"parent): {best['relay']:.3f} s"
        )
        print(f"floor: {out['floor_ratio']:.3f}")
        print(
            f"echo floor (the bridge's worker path, full measurement, {ticks} records answered "
            f"unread by a trivial parent): {best['echo']:.3f} s"
        )
        print(f"echo floor: {out['echo_floor_ratio']:.3f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    print(f"overhead: {out['ratio']:.3f}")
    return out


if __name__ == "__main__":
    main()
