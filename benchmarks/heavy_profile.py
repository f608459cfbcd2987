"""Fit the heavy vehicles' departure profiles to the published route file (SPEC 2).

    python -m benchmarks.heavy_profile [--scenario PATH] [--routes PATH] [--bin-s S]
        [--replicates R] [--pool all|route|stream] [--write]

Per irregular stream (buses and trucks on each straight route) the profile is its departures per
bin of the published file, and a gap shape per route (--pool: one for all streams, per route or
per stream; sumo_bridge.heavy). Prints, per
stream, the two-sample KS p-value of the generated against the published departures BEFORE (the
stream departing in proportion to m(t), no profile) and AFTER (the fitted profile), and with
--write replaces the scenario TOML's marked block of profiles with the fit.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

import msgspec
import numpy as np

from sumo_bridge import heavy
from sumo_bridge.scenario import SCENARIO_DIR, ScenarioError, load_scenario

WINDOWS = (10.0, 60.0, 120.0, 240.0)  # s, the cross-stream bunching statistic's windows
DAYS = 20


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(SCENARIO_DIR / "paper.toml"), help="scenario TOML")
    ap.add_argument("--routes", help="route file to fit (default: the `reference` scenario's)")
    ap.add_argument("--bin-s", type=float, default=360.0, help="profile bin width (s)")
    ap.add_argument("--replicates", type=int, default=200, help="replicates per shape evaluation")
    ap.add_argument("--pool", default="route", choices=heavy.SHAPE_POOLS,
                    help="streams sharing a gap shape")  # fmt: skip
    ap.add_argument("--write", action="store_true", help="write the fit into --scenario")
    args = ap.parse_args(argv)
    scenario = heavy.load_without_profiles(args.scenario)  # its streams follow m(t)
    routes = args.routes or load_scenario("reference").network.route_files[0]
    if scenario.demand is None or not heavy.irregular_streams(scenario.demand):
        print(f"heavy_profile: error: {args.scenario} has no irregular streams", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        fit = heavy.fit_profiles(scenario, routes, args.bin_s, args.replicates, args.pool)
    except ValueError as err:
        print(f"heavy_profile: error: {err}", file=sys.stderr)
        return 2
    fit_s = time.perf_counter() - t0
    before = heavy.ks_pvalues(scenario, routes)
    after = heavy.ks_pvalues(heavy.with_profiles(scenario, fit.profiles), routes)
    try:
        current = heavy.ks_pvalues(load_scenario(args.scenario), routes)
    except ScenarioError as err:  # e.g. streams naming profiles not yet written
        print(f"heavy_profile: note: {err}", file=sys.stderr)
        current = dict.fromkeys(before, float("nan"))
    print(f"fitted to {routes}")
    shapes = ", ".join(f"{g} {k:g}" for g, k in fit.shapes.items())
    print(f"bins of {args.bin_s:g} s; gap shape k-hat per {args.pool}: {shapes} "
          f"({args.replicates} replicates per evaluation, {fit_s:.1f} s)")  # fmt: skip
    print(f"demand seed {scenario.demand.seed}; two-sample KS p, generated vs published:")
    print(f"{'stream':<16} {'n':>4} {'before (m(t))':>14} {'after (fit)':>12} {'as in TOML':>11}")
    for _, s in heavy.irregular_streams(scenario.demand):
        k = (s.route, s.vtype)
        print(f"{heavy.profile_name(s):<16} {s.count:>4} {before[k]:>14.3g} {after[k]:>12.3g} "
              f"{current[k]:>11.3g}")  # fmt: skip
    for p in fit.profiles.values():
        print(f"  {p.name}: weights {[int(w) for w in p.weights]}")
    fitted = heavy.with_profiles(scenario, fit.profiles)
    independent = fitted.replace(demand=msgspec.structs.replace(fitted.demand, modulation=None))
    published = heavy.file_departures(routes, scenario)
    print(
        f"cross-stream pairs within +-w s per departure: published, and the mean over {DAYS} "
        f"days (demand seeds 1-{DAYS}) of the fit with and without the shared modulation"
    )
    for w in WINDOWS:
        pub = heavy.cross_pairs(published, w)
        gen = [
            np.mean([heavy.cross_pairs(heavy.generated_departures(heavy.day(s, d)), w)
                     for d in range(1, DAYS + 1)])
            for s in (fitted, independent)
        ]  # fmt: skip
        print(
            f"  w {w:>4g} s: published {pub:.3f}, modulated {gen[0]:.3f} "
            f"({pub / gen[0] - 1:+.1%}), independent {gen[1]:.3f} ({pub / gen[1] - 1:+.1%})"
        )
    if args.write:
        heavy.write_profiles(args.scenario, fit)
        written = load_scenario(args.scenario)  # the file still loads, and uses the fit
        missing = [
            f"demand.streams[{i}]"
            for i, s in heavy.irregular_streams(written.demand)
            if s.profile != fit.profiles[i]
        ]
        print(f"wrote {len(fit.profiles)} profiles into {args.scenario}")
        if missing:
            print(f"heavy_profile: note: {', '.join(missing)} do not name their fitted profile "
                  f"(profile = \"{{vtype}}_{{route}}\")", file=sys.stderr)  # fmt: skip
            return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
