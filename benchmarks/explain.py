"""Explain one decision of an AIF controller on a published trace (SPEC 6.4).

    python -m benchmarks.explain PATH.csv --seed S --time T [--controller aif_reference|aif]

Replays seed S's logged observations up to tick t = T (so the carried prior is the controller's
own), then prints, for that tick: the observation, the posterior per direction, the predicted
belief under each action, PV, EV and G per action, the decision (and the logged phase), and which
component decided it. G = -(PV + lambda EV) where PV and EV are discounted sums along the policy
that starts with each action, so G(NS) - G(EW) splits exactly into a pragmatic and an epistemic
part; the part whose sign agrees with the difference decided the choice.
"""

from __future__ import annotations

import argparse
import sys

import jax

from closedloop.explain import explain
from traffic_control.model_file import PAPER_MODEL


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.explain", description=__doc__)
    parser.add_argument("path", help="trace CSV (SPEC 6.2 columns)")
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--time", type=float, required=True, help="decision time t, s")
    parser.add_argument("--controller", default="aif_reference", choices=["aif_reference", "aif"])
    parser.add_argument("--model", default=str(PAPER_MODEL), help="model TOML")
    args = parser.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    try:
        print(explain(args.path, args.seed, args.time, args.controller, args.model))
    except (ValueError, KeyError, FileNotFoundError) as err:
        print(f"error: {err.args[0] if err.args else err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
