"""Train IDQN (RESCO.md 8, one network shared by the lights) on a RESCO map through the SUMO pool.

    python -m benchmarks.train_idqn --map M [--episodes E] [--workers W] [--out DIR] [--ship]

closedloop.training.train_network: episodes e..e+W-1 run in lockstep in W SUMO workers on
configs/scenarios/resco/<M>.toml, S0 (RESCO's clean detectors), and share one replay buffer;
episode e uses seed 42000 + e and lasts RESCO's hour (360 decisions). Hyperparameters and the
episodes per map are in configs/models/idqn.toml. Outputs in --out (default results/idqn/<M>):
`state.ckpt` (resumable: re-running the same command continues from it; Ctrl-C or SIGTERM keeps
the last one), `policy.ckpt`, `curve.csv`, `curve.png`. `--ship` copies the finished policy and
curve to checkpoints/idqn/<M>.ckpt and <M>_curve.csv/png (what the sweep's "idqn" loads).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from closedloop import training
from traffic_control.idqn import DEFAULT_CONFIG, load_config


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.train_idqn", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--map", required=True, help="a RESCO map, e.g. cologne1")
    p.add_argument("--episodes", type=int, default=None, help="default: the TOML's for the map")
    p.add_argument("--workers", type=int, default=None, help="parallel SUMO episodes (TOML: 2)")
    p.add_argument("--out", type=Path, default=None, help="default results/idqn/<map>")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="IDQN model TOML")
    p.add_argument("--checkpoint-every", type=int, default=None, help="episodes (default TOML)")
    p.add_argument("--max-decisions", type=int, default=None,
                   help="cut every episode after this many observations (smoke tests)")  # fmt: skip
    p.add_argument("--ship", action="store_true", help="copy the result to checkpoints/idqn/")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    cfg, protocol = load_config(args.config)
    if args.checkpoint_every is not None:
        protocol = protocol.replace(checkpoint_every=args.checkpoint_every)
    out = args.out or training.network_out(args.map)

    def train() -> training.TrainResult:
        return training.train_network(
            args.map, episodes=args.episodes, workers=args.workers, out=out, cfg=cfg,
            protocol=protocol, max_decisions=args.max_decisions, progress=not args.no_progress,
        )  # fmt: skip

    ship = (lambda: training.ship_network(out, args.map)) if args.ship else None
    return training.train_command("train_idqn", args.map, out, train, ship,
                                  f"{args.map}_curve.csv, .png")  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
