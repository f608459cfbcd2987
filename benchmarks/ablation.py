"""Which of the published code's departures from the paper matter (SPEC 8), one at a time.

    python -m benchmarks.ablation [--seeds A-B] [--scenarios 1 2 3 4] [--out DIR]
        [--study differences|gridlock] [--only TEXT ...] [--workers W]

From aif_reference, each difference turned toward the paper; from aif, each toward the published
code; S1's sensor noise off for both. Runs go through the sweep machinery (written as they end;
rerunning the same command resumes). Writes ablation.csv (difference, direction, scenario, metric,
mean_diff, ci_low, ci_high, p_value, ...) and ablation.md in --out.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax

from closedloop import ablation, sweep
from closedloop.interrupt import terminate_as_interrupt
from closedloop.protocol import RESULTS_DIR, SweepConfig, load_sweep, parse_seeds
from sumo_bridge.config import ConfigError


def _flag(base: SweepConfig, flag: str, **changes: Any) -> SweepConfig:
    """``base`` with the changes ``flag`` makes; an error names the flag."""
    try:
        return base.replace(**changes)
    except ConfigError as err:
        raise ConfigError(f"{flag}: {err.what or err}") from None


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1-100", help="inclusive range A-B (default 1-100)")
    ap.add_argument("--scenarios", nargs="+", type=int, default=[1, 2, 3, 4])
    ap.add_argument("--out", help="output folder (default results/ablation[_<study>])")
    ap.add_argument("--study", choices=sorted(ablation.STUDIES), default="differences")
    ap.add_argument(
        "--only", nargs="+", help="only the variants whose 'direction: difference' contains one"
    )
    ap.add_argument("--workers", type=int, help="SUMO worker processes (default the quick sweep's)")
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    sweep.use_compilation_cache()
    suffix = "" if args.study == "differences" else f"_{args.study}"
    out = Path(args.out) if args.out else RESULTS_DIR / f"ablation{suffix}"
    variants = ablation.STUDIES[args.study]()
    if args.only:
        variants = [
            v for v in variants if any(o in f"{v.direction}: {v.difference}" for o in args.only)
        ]
        if not variants:
            print(f"ablation: error: no difference matches {args.only}", file=sys.stderr)
            return 2
    try:
        seeds = parse_seeds(args.seeds, "--seeds")
        base = load_sweep("quick")
        if args.workers is not None:
            min_ready = min(base.min_ready, max(args.workers, 0))
            base = _flag(base, "--workers", workers=args.workers, min_ready=min_ready)
        _flag(base, "--scenarios", scenarios=tuple(args.scenarios))  # checked here, named
        plans = ablation.plan_sweeps(variants, out, seeds, args.scenarios, base)
    except (ValueError, KeyError, FileNotFoundError) as err:  # ConfigError is a ValueError
        print(f"ablation: error: {err}", file=sys.stderr)
        return 2
    total = sum(len(p.prep.keys) for p in plans)
    todo = sum(p.prep.todo for p in plans)
    print(f"ablation {args.study}: {len(variants)} variants, {total} runs ({total - todo} already "
          f"done), seeds {args.seeds}, out {out}", file=sys.stderr)  # fmt: skip
    status = 0
    try:
        with terminate_as_interrupt():
            for plan in plans:
                status |= sweep.run(plan.prep, plan.executor, timing=False, report=False)
    except KeyboardInterrupt:
        saved = sum(p.prep.saved() for p in plans)
        print(f"\nablation: interrupted; {saved} of {total} runs saved in {out}; rerun the same "
              "command to resume", file=sys.stderr)  # fmt: skip
        return 130
    table = ablation.write_outputs(plans, out, seeds, f"Ablation: {args.study}")
    print(f"ablation: {len(table)} rows in {out / 'ablation.csv'} and {out / 'ablation.md'}")
    return status


if __name__ == "__main__":
    sys.exit(main())
