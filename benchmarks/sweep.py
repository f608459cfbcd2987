"""The evaluation end to end: scenarios x controllers x seeds, report and figures.

    python -m benchmarks.sweep [--config PATH] [--maps NAME ...] [--scenarios 0 1 ...]
        [--controllers NAME ...] [--seeds A-B] [--workers W] [--out DIR] [--executor local|ray]
        [--net PATH --routes PATH [--signals PATH]]

Runs are written as they finish; rerunning the same command skips them, so an interrupted sweep
(Ctrl-C or SIGTERM) resumes. Configuration errors exit 2 before any simulation starts.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

import jax

from closedloop import sweep
from closedloop.interrupt import terminate_as_interrupt
from closedloop.protocol import SWEEP_DIR, SweepConfig, SweepConfigError, load_sweep, parse_seeds


def parse_args(argv: Sequence[str] | None) -> tuple[SweepConfig, argparse.Namespace]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(SWEEP_DIR / "quick.toml"), help="sweep TOML")
    ap.add_argument("--maps", nargs="+", help="network maps (configs/scenarios/resco/)")
    ap.add_argument("--scenarios", nargs="+", type=int, help="S0 (clean, maps only) to S4")
    ap.add_argument("--controllers", nargs="+", help="registered controller names")
    ap.add_argument("--seeds", help="inclusive range A-B (or one seed)")
    ap.add_argument("--workers", type=int, help="SUMO worker processes")
    ap.add_argument("--min-ready", type=int, help="streaming batch (0: lockstep); see the TOMLs")
    ap.add_argument("--out", help="output folder (default results/<protocol>/)")
    ap.add_argument("--executor", choices=("local", "ray"), default="local")
    ap.add_argument("--net", help="user-provided .net.xml (with --routes)")
    ap.add_argument("--routes", help="user-provided .rou.xml (with --net)")
    ap.add_argument("--signals", help="a user network's signal protocol TOML (with --net)")
    ap.add_argument("--no-report", action="store_true", help="skip report.md and figures")
    ap.add_argument("--no-timing", action="store_true", help="skip the bare-SUMO timing sample")
    args = ap.parse_args(argv)
    cfg = load_sweep(args.config)
    changes: dict[str, Any] = {}
    if args.maps is not None:
        changes["maps"] = tuple(args.maps)
    if args.scenarios is not None:
        changes["scenarios"] = tuple(args.scenarios)
    if args.controllers is not None:
        changes["controllers"] = tuple(args.controllers)
    if args.seeds is not None:
        changes["seeds"] = parse_seeds(args.seeds, "--seeds")
    if args.workers is not None:
        changes["workers"] = args.workers
        changes["min_ready"] = min(cfg.min_ready, max(args.workers, 0))
    if args.min_ready is not None:
        changes["min_ready"] = args.min_ready
    if args.net is not None or args.routes is not None:
        changes["net_file"], changes["route_file"] = args.net, args.routes
    if args.signals is not None:
        changes["signals_file"] = args.signals
    try:
        return cfg.replace(**changes), args
    except SweepConfigError as err:  # name the flags, not the merged table
        flags = ", ".join(f"--{k.replace('_', '-')}" for k in changes)
        raise SweepConfigError(f"{flags}: {str(err).removeprefix('<sweep>: ')}") from None


def main(argv: Sequence[str] | None = None) -> int:
    jax.config.update("jax_enable_x64", True)  # before any model is built (aif_reference: SPEC 6.2)
    sweep.use_compilation_cache()
    try:
        cfg, args = parse_args(argv)
        prep = sweep.prepare(cfg, args.out)
    except (SweepConfigError, ValueError, KeyError, FileNotFoundError) as err:
        print(f"sweep: error: {err}", file=sys.stderr)
        return 2
    done = len(prep.keys) - prep.todo
    print(
        f"sweep {cfg.name}: {len(prep.keys)} runs ({done} already done), "
        f"{cfg.workers} workers, executor {args.executor}, out {prep.out}",
        file=sys.stderr,
    )
    try:
        with terminate_as_interrupt():
            return sweep.run(
                prep, args.executor, timing=not args.no_timing, report=not args.no_report
            )
    except KeyboardInterrupt:
        print(
            f"\nsweep: interrupted; {prep.saved()} of {len(prep.keys)} runs saved in {prep.out}; "
            "rerun the same command to resume",
            file=sys.stderr,
        )
        return 130


if __name__ == "__main__":
    sys.exit(main())
