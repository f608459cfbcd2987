"""pymdp's classic examples in aifjax, against pymdp 1.0: `python -m benchmarks.pymdp_examples`.

Runs the T-maze (learning the likelihoods) and a grid world (learning the transitions, novelty in
G) with aifjax's categorical-POMDP agent, drives pymdp's ``Agent`` through the same outcomes and
actions, and prints the largest absolute difference of the posteriors over states, q(pi) and the
learned Dirichlet parameters (``perf.pymdp_examples``). The last line is
``max difference vs pymdp: X``; the exit status is 1 when X > 1e-5.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

TOLERANCE = 1e-5


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="seed of the sampled worlds")
    parser.add_argument("--steps", type=int, default=None, help="steps per example")
    args = parser.parse_args(argv)
    from perf import pymdp_examples as pe

    worst = 0.0
    for build in (pe.tmaze, pe.grid_world):
        example = build() if args.steps is None else build(args.steps)
        diffs = pe.compare(example, args.seed)
        shown = ", ".join(f"{k} {v:.3g}" for k, v in diffs.items())
        print(f"{example.name}: {example.steps} steps; max |aifjax - pymdp|: {shown}")
        worst = max(worst, *diffs.values())
    print(f"max difference vs pymdp: {worst:.3g}")
    return 0 if worst <= TOLERANCE else 1


if __name__ == "__main__":
    raise SystemExit(main())
