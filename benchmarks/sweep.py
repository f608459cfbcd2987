"""The evaluation end to end: scenarios x controllers x seeds, report and figures.

    python -m benchmarks.sweep [--config PATH] [--maps NAME ...] [--scenarios 0 1 ...]
        [--controllers NAME ...] [--seeds A-B] [--workers W] [--out DIR] [--executor local|ray]
        [--net PATH --routes PATH [--signals PATH]]

Runs are written as they finish; rerunning the same command skips them, so an interrupted sweep
(Ctrl-C or SIGTERM) resumes. Configuration errors exit 2 before any simulation starts.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from typing import Any

import jax

from closedloop import sweep
from closedloop.interrupt import terminate_as_interrupt
from closedloop.protocol import SWEEP_DIR, SweepConfig, load_sweep, parse_seeds
from sumo_bridge.config import ConfigError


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
    flags: dict[str, str] = {}  # protocol field -> the flag that set it

    def change(field: str, value: Any, flag: str) -> None:
        changes[field], flags[field] = value, flag

    for field in ("maps", "scenarios", "controllers"):
        if getattr(args, field) is not None:
            change(field, tuple(getattr(args, field)), f"--{field}")
    if args.seeds is not None:
        change("seeds", parse_seeds(args.seeds, "--seeds"), "--seeds")
    if args.workers is not None:
        change("workers", args.workers, "--workers")
        change("min_ready", min(cfg.min_ready, max(args.workers, 0)), "--workers")
    if args.min_ready is not None:
        change("min_ready", args.min_ready, "--min-ready")
    if args.net is not None or args.routes is not None:
        change("net_file", args.net, "--net")
        change("route_file", args.routes, "--routes")
    if args.signals is not None:
        change("signals_file", args.signals, "--signals")
    try:
        return cfg.replace(**changes), args
    except ConfigError as err:  # name the flag that set the field, else the protocol file
        field = re.match(r"\w*", err.field)[0]
        if field in flags:
            raise ConfigError(f"{flags[field]}: {err.what}") from None
        raise ConfigError(f"{args.config}: {str(err).removeprefix('<sweep>: ')}") from None


def main(argv: Sequence[str] | None = None) -> int:
    jax.config.update("jax_enable_x64", True)  # before any model is built (aif_reference: SPEC 6.2)
    sweep.use_compilation_cache()
    try:
        cfg, args = parse_args(argv)
        prep = sweep.prepare(cfg, args.out)
    except (ValueError, KeyError, FileNotFoundError) as err:  # ConfigError is a ValueError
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
