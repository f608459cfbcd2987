"""sumo_bridge.env in sumo-rl mode against sumo-rl 1.4.5: observations and rewards, every step.

    python -m benchmarks.env_equality [--maps cologne1 cologne8 single-intersection]
        [--steps N] [--reward diff-waiting-time] [--seed 7] [--action-seed 0]
        [--delta-time S] [--yellow-time S] [--min-green S] [--reads STEPS]

Per map: the same files, `sumo_seed` and random actions for both (sumo-rl on libsumo in its own
subprocess, LIBSUMO_AS_TRACI=1), a whole episode unless `--steps`; printed: the steps compared,
the largest absolute difference of the observations and of each of sumo-rl's four rewards, and
both episodes' wall times. The method is perf.env_equality's. `--reads STEPS` also times the
worker's per-lane reads per decision, lane subscriptions against sumo-rl's per-lane getters
(perf.env_reads). Last line: `max abs diff: X`.
"""

from __future__ import annotations

import argparse
import platform

from perf.env_equality import REWARD_NAMES, compare, map_kwargs
from perf.env_reads import measure as reads


def main(argv: list[str] | None = None) -> float:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", nargs="+", default=["cologne1", "cologne8", "single-intersection"])
    ap.add_argument("--steps", type=int, default=None, help="decisions (default: whole episode)")
    ap.add_argument("--reward", default="diff-waiting-time", choices=REWARD_NAMES,
                    help="the reward sumo-rl's environment is built with")  # fmt: skip
    ap.add_argument("--seed", type=int, default=7, help="sumo_seed of both")
    ap.add_argument("--action-seed", type=int, default=0)
    ap.add_argument("--delta-time", type=int, default=None)
    ap.add_argument("--yellow-time", type=int, default=None)
    ap.add_argument("--min-green", type=int, default=None)
    ap.add_argument("--reads", type=int, default=None, metavar="STEPS",
                    help="also time the lane reads over this many decisions per map")  # fmt: skip
    args = ap.parse_args(argv)
    if args.steps is not None and args.steps < 1:
        ap.error(f"--steps must be >= 1, got {args.steps}")
    overrides = {k: v for k in ("delta_time", "yellow_time", "min_green")
                 if (v := getattr(args, k)) is not None}  # fmt: skip
    setting = overrides or "sumo-rl defaults"
    print(f"# {platform.node()} python {platform.python_version()}; sumo-rl 1.4.5 on libsumo; "
          f"reward {args.reward}; sumo_seed {args.seed}; {setting}")  # fmt: skip
    heads = "  ".join(f"{r:>17}" for r in REWARD_NAMES)
    print(f"map                  steps agents  obs diff   {heads}  ours s  sumo-rl s")
    worst = 0.0
    for name in args.maps:
        r = compare(name, args.steps, args.reward, args.seed, args.action_seed, **overrides)
        worst = max(worst, r.worst)
        rewards = "  ".join(f"{r.reward_max_diff[k]:17.3g}" for k in REWARD_NAMES)
        print(f"{name:20} {r.steps:5d} {r.agents:6d}  {r.obs_max_diff:8.3g}   {rewards}  "
              f"{r.ours_s:6.1f}  {r.sumo_rl_s:9.1f}")  # fmt: skip
    for name in args.maps if args.reads else ():
        r = reads(map_kwargs(name), args.reads)
        ways = ", ".join(f"{k} {v:.1f} us" for k, v in r["us"].items())
        print(f"reads {name} ({r['lanes']} lanes, {r['steps']} decisions): {ways} per decision")
    print(f"max abs diff: {worst:.3g}")
    return worst


if __name__ == "__main__":
    main()
