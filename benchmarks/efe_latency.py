"""Latency of one AIF decision and of pymdp's agent step: `python -m benchmarks.efe_latency`.

Times the shipped ``aif_reference`` and ``aif`` controllers' step (vmapped, batch 1, 8, 64, 512)
against the published numpy loop and the dispatch floor, the categorical agent against pymdp,
and the full agent step with learning on pymdp's T-maze and grid world against pymdp 1.0's
``infer_and_plan`` at batch 1, 64, 1,024 and 4,096 with XLA's peak-memory estimate, and each of
its stages alone (the cases: ``perf.efe``, ``perf.efe_learning``). Compile time is reported
apart; each figure is the median of repeated calls; the ratios come from this one run. The
whole run is pinned to one core by default (``--cpus``; see ``perf.timing.pin_cpus``);
``--cpus all`` leaves it as started. ``--quick``: the pymdp-example steps at batch 1 only.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path

from perf.timing import pinned


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument(
        "--quick", action="store_true", help="the pymdp-example steps at batch 1 only (tests)"
    )
    parser.add_argument(
        "--cases",
        choices=("all", "controllers", "pymdp"),
        default="all",
        help="which cases: all (default), the controllers and the categorical agent, or the "
        "full agent step on pymdp's examples (and its stages)",
    )
    parser.add_argument(
        "--cpus",
        default="one",
        help="CPU affinity of the whole run (every implementation): 'one' (default: the first "
        "allowed core), 'all' (as started), or a comma list of core ids",
    )
    args = parser.parse_args(argv)
    with pinned(args.cpus):  # before JAX starts its threads
        import jax

        jax.config.update("jax_enable_x64", True)  # aif_reference decides in float64
        from perf.efe import run

        result = run(quick=args.quick, cases=args.cases)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))
    if not math.isfinite(sum(c["us_per_call"] for c in result["cases"])):
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
