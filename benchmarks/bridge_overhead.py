"""Bridge overhead: bare SUMO stepping vs the supervised pool with full per-tick measurement.

    python -m benchmarks.bridge_overhead [--scenario paper] [--seeds 8] [--workers 2]
        [--repeats 3] [--json PATH] [--floor] [--bare-workers B]

`--scenario resco/ingolstadt21` (any network scenario): the bridge runs the full RESCO
measurement (sumo_bridge.measure) with the lights on the net's own programs, to the map's end.

The method is perf.bridge's: bare SUMO with the bridge's outputs, the bridge (`run_batch`, the
light left to SUMO's program, the same traffic), bare SUMO with no outputs, alternated; the
figure is the ratio of the fastest repeats. Last line: `overhead: R`.

`--floor` adds the relay floor (bare stepping with the bridge's pipe round trip per tick and a
trivial parent; `floor: R`) and the echo floor (the bridge's worker path, each record answered
unread; `echo floor: R`); the bridge can only cost more than the echo floor. `--bare-workers B`
times the bare halves in a separate pool of B workers.
"""

from __future__ import annotations

import argparse
import json

from perf.bridge import Mismatch, overhead
from sumo_bridge import load_scenario


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper", help="e.g. paper, resco/cologne8")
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
    try:
        out = overhead(
            load_scenario(args.scenario),
            list(range(1, args.seeds + 1)),
            workers=args.workers,
            repeats=args.repeats,
            min_ready=args.min_ready or None,
            spin_s=None if args.spin_us is None else args.spin_us * 1e-6,
            measure_mode=args.measure_mode,
            floor=args.floor,
            bare_workers=args.bare_workers,
        )
    except Mismatch as e:
        raise SystemExit(str(e)) from e
    ticks = out["ticks"]
    print(
        f"bridge_overhead: scenario {out['scenario']} ({out['lights']} lights), N = {args.seeds} "
        f"seeds, W = {args.workers} "
        f"workers (bare: {out['bare_workers']}), {args.measure_mode} measurement, fastest of "
        f"{args.repeats} repeats, "
        f"SUMO {out['sumo_version']}, {out['machine']}, load {out['load_average_1min']:.2f}"
    )
    print(f"bare SUMO, same outputs (tripinfo+emissions, statistics): {out['bare_s']:.3f} s")
    print(f"bare SUMO, no outputs: {out['bare_plain_s']:.3f} s")
    print(f"bridge (pool, full measurement, {ticks} ticks): {out['bridge_s']:.3f} s")
    print(
        f"ratios: bridge/bare median {out['ratio_median']:.3f}, bridge/no-outputs "
        f"{out['ratio_vs_plain']:.3f}; CPU time bridge/bare {out['cpu_ratio']:.3f}, "
        f"bridge/no-outputs {out['cpu_ratio_vs_plain']:.3f}"
    )
    if args.floor:
        print(
            f"relay floor (bare SUMO + a pipe round trip per tick, {out['round_trips']} round "
            f"trips, trivial parent): {out['relay_s']:.3f} s"
        )
        print(f"floor: {out['floor_ratio']:.3f}")
        print(
            f"echo floor (the bridge's worker path, full measurement, {ticks} records answered "
            f"unread by a trivial parent): {out['echo_s']:.3f} s"
        )
        print(f"echo floor: {out['echo_floor_ratio']:.3f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    print(f"overhead: {out['ratio']:.3f}")
    return out


if __name__ == "__main__":
    main()
