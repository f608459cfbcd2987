"""Train (or evaluate) the DQN baseline of SPEC 7 on one scenario through the SUMO worker pool.

    python -m benchmarks.train_dqn --scenario N [--episodes E] [--workers W] [--out DIR] [--ship]
    python -m benchmarks.train_dqn --scenario N --evaluate [--checkpoint PATH] [--eval-seeds K]

Training (closedloop.training.train): episodes e..e+W-1 run in lockstep in W SUMO workers and
share one replay buffer; episode e uses seed 42000 + e and the scenario's disturbances and is cut
at t = 4000 s. Outputs in --out (default results/dqn/S{N}): `state.ckpt` (resumable: re-running
the same command continues from it; Ctrl-C or SIGTERM keeps the last one), `policy.ckpt`,
`curve.csv`, `curve.png`. `--ship` copies the finished policy and curve to
checkpoints/dqn/dqn_S{N}.* (what the sweep loads).

Evaluation (closedloop.training.evaluate): the greedy policy and the rule-based controller on
seeds 1..K; prints their mean cumulative idle and switches as one JSON line.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import jax

from closedloop import training
from traffic_control.dqn import DEFAULT_CONFIG, load_config


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.train_dqn", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--scenario", required=True, help="1-4 (or S1-S4)")
    p.add_argument("--episodes", type=int, default=None, help="default: the paper's (TOML)")
    p.add_argument("--workers", type=int, default=2, help="parallel SUMO episodes (default 2)")
    p.add_argument("--out", type=Path, default=None, help="default results/dqn/S{N}")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="DQN model TOML")
    p.add_argument("--checkpoint-every", type=int, default=None, help="episodes (default TOML)")
    p.add_argument("--max-ticks", type=int, default=None, help="truncate episodes (smoke tests)")
    p.add_argument("--ship", action="store_true", help="copy the result to checkpoints/")
    p.add_argument("--evaluate", action="store_true", help="evaluate a policy checkpoint")
    p.add_argument("--checkpoint", type=Path, default=None, help="policy to evaluate")
    p.add_argument("--eval-seeds", type=int, default=10, help="evaluation seeds 1..K")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    jax.config.update("jax_enable_x64", True)  # the sensor channel's float64 binomials
    scenario = training.scenario_name(args.scenario)
    cfg, protocol = load_config(args.config)
    if args.checkpoint_every is not None:
        protocol = protocol.replace(checkpoint_every=args.checkpoint_every)
    if args.evaluate:
        report = training.evaluate(scenario, args.checkpoint, seeds=range(1, args.eval_seeds + 1),
                                   workers=args.workers, cfg=cfg)  # fmt: skip
        print(json.dumps({k: v for k, v in report.items() if k not in ("dqn", "rule_based")}))
        return 0
    out = args.out or training.default_out(scenario)

    def train() -> training.TrainResult:
        return training.train(scenario, episodes=args.episodes, workers=args.workers, out=out,
                              cfg=cfg, protocol=protocol, max_ticks=args.max_ticks,
                              progress=not args.no_progress)  # fmt: skip

    ship = (lambda: training.ship(out, scenario)) if args.ship else None
    return training.train_command("train_dqn", scenario, out, train, ship, ".csv, .png",
                                  workers=args.workers)  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
