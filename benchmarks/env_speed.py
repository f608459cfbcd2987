"""Environment speed against sumo-rl 1.4.5: env steps/s and agent-steps/s, random actions.

    python -m benchmarks.env_speed [--maps cologne1 cologne8 grid4x4] [--sizes 2 4 8 16]
                                   [--steps 360] [--quick]

perf.env_speed: per map, sumo-rl on libsumo (LIBSUMO_AS_TRACI=1, its SumoEnvironment without info
metrics) in one process and in `--procs` spawned processes, then `sumo_bridge.env.parallel_env`
(one simulation) and `vector_env(num_envs=N)` for each N of --sizes, each run `--steps` decisions
per simulation after its reset (RESCO's hour: 360 decisions of 10 s, yellow 3 s), the same seeded
uniform random actions. Prints the table with each row's ratio to sumo-rl's best on its map, then
`min ratio vs sumo-rl: X` (the worst map's best vectorised ratio). `--quick`: cologne1, 20 steps,
N = 2 (a test of the command, not a measurement).
"""

from __future__ import annotations

import argparse
import os
import platform
from collections.abc import Sequence

from perf import env_speed


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.env_speed", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--maps", nargs="+", default=["cologne1", "cologne8", "grid4x4"])
    p.add_argument("--sizes", nargs="+", type=int, default=[2, 4, 8, 16],
                   help="vector_env's num_envs")  # fmt: skip
    p.add_argument("--procs", type=int, default=2, help="sumo-rl's processes (vectorised form)")
    p.add_argument("--steps", type=int, default=360, help="decisions per simulation")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--quick", action="store_true", help="cologne1, 20 steps, N = 2")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.quick:
        args.maps, args.sizes, args.steps = ["cologne1"], [2], 20
    if args.steps < 1 or any(n < 2 for n in args.sizes) or args.procs < 2:
        raise SystemExit("env_speed: --steps >= 1, --sizes >= 2 and --procs >= 2")
    print(f"# {platform.node()}: {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; "
          f"{args.steps} decisions per simulation", flush=True)  # fmt: skip
    rows = []
    for m in args.maps:
        runs = [
            (env_speed.sumo_rl_speed, 1),
            (env_speed.sumo_rl_speed, args.procs),
            (env_speed.env_speed, 1),
            *[(env_speed.env_speed, n) for n in args.sizes],
        ]
        for fn, n in runs:
            rows.append(fn(m, n, args.steps, args.seed))
            print(env_speed.table(rows)[-1], flush=True)
    print()
    print("\n".join(env_speed.table(rows)))
    print(f"min ratio vs sumo-rl: {env_speed.min_ratio(rows):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
