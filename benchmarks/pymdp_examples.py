"""pymdp's classic examples in aifjax, against pymdp 1.0: `python -m benchmarks.pymdp_examples`.

Runs every comparison of ``perf.pymdp_examples.CASES``: the T-maze (learning the likelihoods)
and a grid world (learning the transitions, novelty in G) with aifjax's categorical-POMDP agent,
and the planners (sophisticated inference: pymdp's SI example and depth 3 on the T-maze and grid
world; MCTS with mctx; inductive inference), driving pymdp through the same outcomes and
actions, and prints the largest absolute difference of each compared quantity (posteriors over
states, q(pi), learned Dirichlet parameters, reachability). The last line is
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
    parser.add_argument("--only", nargs="*", default=None, help="names of the cases to run")
    args = parser.parse_args(argv)
    from perf import pymdp_examples as pe

    names = [c.name for c in pe.CASES]
    unknown = sorted(set(args.only or []) - set(names))
    if unknown:
        parser.error(f"unknown case(s) {unknown}; known: {names}")
    worst = 0.0
    for case in pe.CASES:
        if args.only is not None and case.name not in args.only:
            continue
        diffs = case.run(args.seed, args.steps)
        shown = ", ".join(f"{k} {v:.3g}" for k, v in diffs.items())
        print(f"{case.name}: max |aifjax - pymdp|: {shown}", flush=True)
        worst = max(worst, *diffs.values())
    print(f"max difference vs pymdp: {worst:.3g}")
    return 0 if worst <= TOLERANCE else 1


if __name__ == "__main__":
    raise SystemExit(main())
