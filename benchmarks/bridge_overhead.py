"""Bridge overhead: bare SUMO stepping vs the supervised pool with full per-tick measurement.

    python -m benchmarks.bridge_overhead [--seeds 8] [--workers 2] [--repeats 3] [--json PATH]

Both halves run the paper scenario's seeds in the same W spawned worker processes. Bare: each run
steps to the end with the static program and no outputs. Bridge: `run_batch` in lockstep chunks of
W with the full measurement (SPEC 4), tripinfo/statistics/emission outputs and the trip-level
summary, and a controller that always answers -1 (leave SUMO's program running), so the traffic is
the same in both (checked: equal end times). Each half is timed `--repeats` times, alternating;
the figure is the ratio of the medians. Last line: `overhead: R`.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import numpy as np

from sumo_bridge import SumoPool, load_scenario, run_batch, sumo_version


def _leave_light(chunk):
    def policy(batch):
        return np.full(batch.done.shape, -1, dtype=np.int32)

    return policy


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--seeds", type=int, default=8, help="number of seeds N (1..N)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes W")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=None, help="write the figures to this path")
    ap.add_argument(
        "--measure-mode", default="ordered", choices=("ordered", "edge"), help="see RunConfig"
    )
    args = ap.parse_args(argv)
    scenario = load_scenario(args.scenario)
    seeds = list(range(1, args.seeds + 1))
    bare_times, plain_times, bridge_times = [], [], []
    with SumoPool(
        scenario, workers=args.workers, timeout_s=120, measure_mode=args.measure_mode
    ) as pool:
        pool.bare_runs(seeds[: args.workers])  # warm-up: workers imported libsumo, files cached
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            bare = pool.bare_runs(seeds)
            bare_times.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            results = run_batch(scenario, seeds, _leave_light, pool=pool, initial_phase=None)
            bridge_times.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            pool.bare_runs(seeds, trip_outputs=False)
            plain_times.append(time.perf_counter() - t0)
    ends_bare = [end for _, end in bare]
    ends_bridge = [r.summary.end_time for r in results]
    if ends_bare != ends_bridge:
        raise SystemExit(f"traffic differs: bare end times {ends_bare} vs bridge {ends_bridge}")
    ticks = sum(r.summary.n_ticks for r in results)
    bare_s, bridge_s = statistics.median(bare_times), statistics.median(bridge_times)
    plain_s = statistics.median(plain_times)
    out = {
        "bare_s": bare_s,
        "bridge_s": bridge_s,
        "ratio": bridge_s / bare_s,
        "bare_plain_s": plain_s,
        "ratio_vs_plain": bridge_s / plain_s,
        "bare_runs_s": bare_times,
        "bridge_runs_s": bridge_times,
        "bare_plain_runs_s": plain_times,
        "measure_mode": args.measure_mode,
        "seeds": args.seeds,
        "workers": args.workers,
        "scenario": scenario.label,
        "ticks": ticks,
        "sumo_version": sumo_version(),
        "machine": f"{platform.machine()} {os.cpu_count()} cpus, {platform.platform()}",
        "python": sys.version.split()[0],
    }
    print(
        f"bridge_overhead: scenario {out['scenario']}, N = {args.seeds} seeds, W = {args.workers} "
        f"workers, {args.repeats} repeats (median), SUMO {out['sumo_version']}, {out['machine']}"
    )
    print(f"bare SUMO, same SUMO outputs (tripinfo, emissions, statistics): {bare_s:.3f} s")
    print(
        f"bare SUMO, no outputs at all: {plain_s:.3f} s (bridge / this = {bridge_s / plain_s:.3f})"
    )
    print(f"bridge (pool, full measurement, {ticks} ticks): {bridge_s:.3f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    print(f"overhead: {out['ratio']:.3f}")
    return out


if __name__ == "__main__":
    main()
