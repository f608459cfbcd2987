"""Replay a published trace file through a controller and count phase mismatches (SPEC 6.2).

    python -m benchmarks.replay_traces PATH.csv [--controller aif_reference] [--model TOML]

Feeds each seed's logged observations (observed counts, CO2, bus counts) in time order through the
controller from its initial state, all seeds in one jitted, vmapped scan, and compares the decided
phase with the logged ``phase`` column. Prints one line per seed, then ``mismatches: N of M ticks``;
exits 0 only when N = 0. A malformed file exits 2 with the offending row named.
"""

from __future__ import annotations

import argparse
import sys

import jax
import numpy as np

from closedloop.replay import replay_file
from closedloop.traces import PHASE_OF_ACTION
from traffic_control.model_file import PAPER_MODEL
from traffic_control.registry import make


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.replay_traces", description=__doc__)
    parser.add_argument("path", help="trace CSV (SPEC 6.2 columns)")
    parser.add_argument("--controller", default="aif_reference")
    parser.add_argument("--model", default=str(PAPER_MODEL), help="model TOML")
    parser.add_argument("--float32", action="store_true", help="do not enable float64")
    args = parser.parse_args(argv)
    if not args.float32:
        jax.config.update("jax_enable_x64", True)
    try:
        controller, params = make(args.controller, model=args.model)
        runs, batch, actions, _, run_s, compile_s = replay_file(args.path, controller, params)
    except (ValueError, KeyError, FileNotFoundError) as err:
        print(f"error: {err.args[0] if err.args else err}", file=sys.stderr)
        return 2
    phase = np.asarray(PHASE_OF_ACTION)[actions]
    mismatch = (phase != batch["phase"]) & batch["valid"]
    for i, run in enumerate(runs):
        n = int(batch["valid"][i].sum())
        bad = np.nonzero(mismatch[i])[0]
        first = (
            f" (first at t = {run.time[bad[0]]:g} s, row {run.rows[bad[0]]})" if bad.size else ""
        )
        print(f"scenario {run.scenario} seed {run.seed}: {n} ticks, {bad.size} mismatches{first}")
    total, ticks = int(mismatch.sum()), int(batch["valid"].sum())
    print(
        f"# {args.controller}: {len(runs)} runs in one jitted scan, {run_s:.3f} s "
        f"({1e3 * run_s / ticks:.4f} ms per decision; compile {compile_s:.2f} s apart) on "
        f"{jax.devices()[0].device_kind}, jax {jax.__version__}",
        file=sys.stderr,
    )
    print(f"mismatches: {total} of {ticks} ticks")
    return 0 if total == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
