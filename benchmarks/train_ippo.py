"""Train RESCO's IPPO (RESCO.md 8, an actor-critic per light) on a RESCO map through vector_env.

    python -m benchmarks.train_ippo --map M [--episodes E] [--workers W] [--out DIR] [--ship]

closedloop.ippo_training.train_ippo: W simulations of configs/scenarios/resco/<M>.toml, S0
(RESCO's clean detectors), stepped together by `sumo_bridge.env.vector_env` (multi-agent form,
drq observations, wait_norm rewards); episode e uses seed 42000 + e and lasts RESCO's hour (360
decisions); each light's PPO update every 1,024 of its steps. Hyperparameters and the episodes
per map are in configs/models/ippo.toml. Outputs in --out (default results/ippo/<M>):
`state.ckpt` (resumable: re-running the same command continues from it; Ctrl-C or SIGTERM keeps
the last one), `policy.ckpt`, `curve.csv`, `curve.png`. `--ship` copies the finished policy and
curve to checkpoints/ippo/<M>/ (what the sweep's "ippo" loads).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from closedloop import ippo_training, training
from traffic_control.ippo import DEFAULT_CONFIG, load_config


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.train_ippo", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--map", required=True, help="a RESCO map, e.g. cologne1")
    p.add_argument("--episodes", type=int, default=None, help="default: the TOML's for the map")
    p.add_argument("--workers", type=int, default=None, help="simulations at once (TOML: 4)")
    p.add_argument("--out", type=Path, default=None, help="default results/ippo/<map>")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="IPPO model TOML")
    p.add_argument("--checkpoint-every", type=int, default=None, help="episodes (default TOML)")
    p.add_argument("--max-decisions", type=int, default=None,
                   help="cut every episode after this many decisions (smoke tests)")  # fmt: skip
    p.add_argument("--ship", action="store_true", help="copy the result to checkpoints/ippo/")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    cfg, protocol = load_config(args.config)
    if args.checkpoint_every is not None:
        protocol = protocol.replace(checkpoint_every=args.checkpoint_every)
    out = args.out or ippo_training.ippo_out(args.map)

    def train() -> training.TrainResult:
        return ippo_training.train_ippo(
            args.map, episodes=args.episodes, workers=args.workers, out=out, cfg=cfg,
            protocol=protocol, max_decisions=args.max_decisions, progress=not args.no_progress,
        )  # fmt: skip

    ship = (lambda: ippo_training.ship(out, args.map)) if args.ship else None
    return training.train_command("train_ippo", args.map, out, train, ship,
                                  "curve.csv, curve.png")  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
