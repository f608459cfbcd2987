"""One decision call for every light of R simulations on a map, per light-decision, per controller,
beside the same call on a one-light map (the ratio: how the call grows with the lights).

    python -m benchmarks.decision_cost [--map ingolstadt21] [--reference cologne1] [--rows 16]
        [--controllers NAME ...] [--junction NAME ...] [--repeats N] [--json PATH]

With a map-fitted controller (aif_net, aif_net_online; the map's fitted model, fitted first if not
cached), the paper's junction controllers (`--junction`, default aif_reference and aif) are timed
at the same rows, and each such controller's cost per light-decision is compared with theirs.
Last line: `ratio <map>/<reference>: R` for the first controller (call time, same rows).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import jax

from perf.decision import map_plans, time_decision, time_junction
from traffic_control import registry

DEFAULT = ("max_pressure", "greedy", "random", "fixed_time", "rule_based", "aif_net")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", default="ingolstadt21")
    ap.add_argument("--reference", default="cologne1", help="a one-light map")
    ap.add_argument("--rows", type=int, default=16)
    ap.add_argument("--controllers", nargs="+", default=list(DEFAULT))
    ap.add_argument("--junction", nargs="*", default=["aif_reference", "aif"],
                    help="junction controllers to compare a fitted network AIF with")  # fmt: skip
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)  # as in the sweep
    results = []
    for name in (args.map, args.reference):
        plans, scenario = map_plans(name)
        for c in args.controllers:
            r = time_decision(c, plans, scenario, args.rows, args.repeats)
            r["map"] = name
            results.append(r)
            print(
                f"{name:>12s} {c:>14s}: {r['lights']:2d} lights x {args.rows} rows, call "
                f"{1e6 * r['call_s']:8.1f} us, {1e6 * r['per_light_decision_s']:6.2f} us per "
                f"light-decision, CPU {1e6 * r['cpu_s']:8.1f} us per call (compile "
                f"{r['compile_s']:.2f} s)"
            )
    by = {(r["map"], r["controller"]): r for r in results}
    for c in args.controllers:
        ratio = by[(args.map, c)]["call_s"] / by[(args.reference, c)]["call_s"]
        cpu = by[(args.map, c)]["cpu_s"] / by[(args.reference, c)]["cpu_s"]
        print(f"{c}: call on {args.map} / on {args.reference} = {ratio:.2f} (CPU time {cpu:.2f})")
    fitted = [c for c in args.controllers if registry.registration(c).network_source == "fitted"]
    for j in args.junction if fitted else ():
        r = time_junction(j, args.rows, args.repeats)
        r["map"] = "junction"
        results.append(r)
        print(
            f"{'junction':>12s} {j:>14s}: 1 light x {args.rows} rows, call "
            f"{1e6 * r['call_s']:8.1f} us, {1e6 * r['per_light_decision_s']:6.2f} us per "
            f"light-decision, CPU {1e6 * r['cpu_s']:8.1f} us per call (compile "
            f"{r['compile_s']:.2f} s)"
        )
        for c in fitted:
            net = by[(args.map, c)]
            per = net["per_light_decision_s"] / r["per_light_decision_s"]
            cpu = (net["cpu_s"] / (args.rows * net["lights"])) / (r["cpu_s"] / args.rows)
            print(f"{c}: per light-decision on {args.map} / {j} per junction decision = "
                  f"{per:.3f} (CPU time {cpu:.3f})")  # fmt: skip
    first = args.controllers[0]
    ratio = by[(args.map, first)]["call_s"] / by[(args.reference, first)]["call_s"]
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"results": results, "device": jax.devices()[0].device_kind}, f, indent=1)
    print(f"ratio {args.map}/{args.reference}: {ratio:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
