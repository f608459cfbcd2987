"""Swap one part of a generated day for the published file's and measure the effect, paired by seed.

    python -m benchmarks.demand_parts [--days 20260317 ...] [--parts heavy buses ...]
        [--seeds 1-20] [--scenarios 1] [--controllers rule_based] [--metric cum_idle]
        [--out /tmp/demand_parts]

Per variant (the published route file; each generated day, by demand seed; each day with one part
of it, sumo_bridge.splice.PARTS, taken from the published file) it runs the controllers on the
generated network and prints the mean and the paired difference against the published file's runs
of the same seeds (mean and 95 % interval, % of the published mean). Runs are kept in --out, so a
rerun resumes.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import jax
import pandas as pd

from closedloop import demand_parts as dp
from closedloop.protocol import load_sweep, parse_seeds
from sumo_bridge.config import ConfigError
from sumo_bridge.scenario import load_scenario
from sumo_bridge.splice import PARTS


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper", help="the generated scenario (name or TOML)")
    ap.add_argument("--days", nargs="+", type=int, help="demand seeds (default: the scenario's)")
    ap.add_argument("--parts", nargs="*", default=["heavy", "buses", "trucks"],
                    choices=list(PARTS), help="parts to swap in")  # fmt: skip
    ap.add_argument("--seeds", default="1-20", help="run seeds, A-B")
    ap.add_argument("--scenarios", nargs="+", type=int, default=[1])
    ap.add_argument("--controllers", nargs="+", default=["rule_based"])
    ap.add_argument("--metric", default="cum_idle")
    ap.add_argument("--workers", type=int, default=16)
    ap.add_argument("--out", default="/tmp/demand_parts")
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    try:
        scenario = load_scenario(args.scenario)
        if scenario.demand is None:
            raise ConfigError(f"scenario {args.scenario!r} has no [demand] to draw days from")
        cfg = load_sweep("quick").replace(
            scenarios=tuple(args.scenarios), controllers=tuple(args.controllers),
            workers=args.workers, min_ready=min(8, args.workers),
        )  # fmt: skip
        seeds = parse_seeds(args.seeds, "--seeds")
    except ConfigError as err:
        print(f"demand_parts: error: {err}", file=sys.stderr)
        return 2
    out = Path(args.out)
    published = Path(load_scenario("reference").network.route_files[0])
    days = args.days or [scenario.demand.seed]
    net = dp.net_file(scenario)
    found = dp.variants(scenario, published, days, args.parts, out)
    runs = pd.concat([dp.run_variant(cfg, net, v, out, seeds) for v in found])
    runs.to_parquet(out / "runs.parquet")
    table = dp.effects(runs, args.metric)
    table.to_csv(out / "effects.csv", index=False)
    print(f"{args.metric}: paired against the published file, seeds {args.seeds}")
    for r in table.itertuples():
        print(f"S{r.scenario} {r.controller:<14} {r.variant:<24} n={r.n:<3} mean {r.mean:>10.1f} "
              f"{r.pct:+6.1f} % [{r.pct_low:+.1f}, {r.pct_high:+.1f}]")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
