"""Two sweep outputs side by side: identical run metrics and identical actions on every tick?

    python -m benchmarks.compare_sweeps DIR_A DIR_B [--trace-rtol R]

Compares runs.parquet (every metric and trip-level column, by scenario, controller and seed) and
ticks.parquet (the action, phase and light set at every tick; the numeric trace columns within
``--trace-rtol``, since XLA may compile a batch differently). Last line: `identical: yes|no`;
exit 0 only when identical.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

RUN_KEY = ["map", "scenario", "controller", "seed"]
TICK_KEY = [*RUN_KEY, "tick"]
# Columns that name a configuration or a machine, not a result (decision timings included).
IGNORED = {"config_hash", "network", "retried", "error", "decide_s", "light_decisions"}
EXACT_TICKS = ("action", "phase", "light_set", "observed_ns", "observed_ew")


def _load(folder: Path, name: str, key: list[str]) -> pd.DataFrame:
    """The table sorted by its key, without columns that hold no value (another controller's)."""
    table = pd.read_parquet(folder / name).dropna(axis=1, how="all")
    if "map" not in table:  # outputs from before maps: the junction's runs
        table["map"] = ""
    return table.sort_values(key).reset_index(drop=True)


def _differences(a: pd.DataFrame, b: pd.DataFrame, key: list[str], rtol: float) -> list[str]:
    """What differs between two tables with the same key columns."""
    if not a[key].equals(b[key]):
        return [f"different rows: {len(a)} against {len(b)}"]
    out = []
    for col in sorted((set(a) | set(b)) - set(key) - IGNORED):
        if col not in a or col not in b:
            out.append(f"{col}: only in {'the first' if col in a else 'the second'}")
            continue
        x, y = a[col], b[col]
        if x.dtype.kind in "fc" and col.startswith("trace_") and rtol > 0:
            same = np.isclose(x, y, rtol=rtol, atol=0.0, equal_nan=True)
        else:
            same = ((x == y) | (x.isna() & y.isna())).to_numpy()
        if not np.all(same):
            out.append(f"{col}: {int(np.size(same) - np.count_nonzero(same))} rows differ")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("first", type=Path)
    ap.add_argument("second", type=Path)
    ap.add_argument("--trace-rtol", type=float, default=1e-12, help="for trace_* columns")
    args = ap.parse_args(argv)
    runs = _differences(
        _load(args.first, "runs.parquet", RUN_KEY),
        _load(args.second, "runs.parquet", RUN_KEY),
        RUN_KEY,
        0.0,
    )
    ticks_a = _load(args.first, "ticks.parquet", TICK_KEY)
    ticks_b = _load(args.second, "ticks.parquet", TICK_KEY)
    ticks = _differences(ticks_a, ticks_b, TICK_KEY, args.trace_rtol)
    print(f"runs: {len(ticks_a.groupby(RUN_KEY))} compared; ticks: {len(ticks_a)} compared")
    for line in runs:
        print(f"runs.parquet {line}")
    for line in ticks:
        print(f"ticks.parquet {line}")
    exact = [c for c in EXACT_TICKS if c in ticks_a]
    same_actions = not any(line.split(":")[0] in exact for line in ticks) and len(ticks_a) == len(
        ticks_b
    )
    print(f"actions identical on every tick: {'yes' if same_actions else 'no'}")
    identical = not runs and not ticks
    print(f"identical: {'yes' if identical else 'no'}")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
