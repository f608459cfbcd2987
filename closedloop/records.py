"""Sweep results: each run's row and tick columns, on disk one file pair per finished run,
written atomically as it finishes, merged at the end.

A run's key is (scenario, controller, seed, config hash). `runs/<key>.json` (its row of
runs.parquet) is written after `ticks/<key>.parquet` (its per-tick records), each through a
temporary file and `os.replace`, so a key whose JSON exists is complete; a rerun skips it. An
interrupted sweep therefore loses at most the runs in flight.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from closedloop.driver import RunOutput
from closedloop.files import atomic_write
from sumo_bridge.generate import day_seed
from sumo_bridge.scenario import Demand

Record = tuple[str, dict[str, Any], dict[str, np.ndarray] | None]  # (key, row, ticks)


def run_key(scenario: int, controller: str, seed: int, config_hash: str, map_name: str = "") -> str:
    """A run's file name: (map,) scenario, controller, seed and config hash."""
    prefix = f"{map_name}__" if map_name else ""
    return f"{prefix}S{scenario}__{controller}__seed{seed}__{config_hash}"


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item"):
        return _json_safe(value.item())
    return value


class RunStore:
    """The per-run files of one output folder."""

    def __init__(self, out_dir: str | Path):
        self.out = Path(out_dir)
        self.runs_dir = self.out / "runs"
        self.ticks_dir = self.out / "ticks"

    def done_keys(self) -> set[str]:
        if not self.runs_dir.is_dir():
            return set()
        done = set()
        for p in self.runs_dir.glob("*.json"):
            row = json.loads(p.read_text())
            if row.get("status") == "ok":
                done.add(p.stem)
        return done

    def write(self, key: str, row: dict[str, Any], ticks: dict[str, np.ndarray] | None) -> None:
        """A run's ticks (columns of equal length; only for a successful run) then its row; a
        failed run leaves no ticks."""
        ticks_path = self.ticks_dir / f"{key}.parquet"
        if ticks is not None and row.get("status") == "ok":
            table = pa.table(ticks)  # straight from the numpy columns: half pandas' time
            atomic_write(ticks_path, lambda t: pq.write_table(table, t))
        else:
            ticks_path.unlink(missing_ok=True)
        text = json.dumps({k: _json_safe(v) for k, v in row.items()}, indent=1, sort_keys=True)
        atomic_write(self.runs_dir / f"{key}.json", lambda t: Path(t).write_text(text))

    def load_runs(self, keys: Iterable[str] | None = None) -> pd.DataFrame:
        paths = sorted(self.runs_dir.glob("*.json")) if self.runs_dir.is_dir() else []
        wanted = None if keys is None else set(keys)
        rows = [json.loads(p.read_text()) for p in paths if wanted is None or p.stem in wanted]
        return pd.DataFrame(rows)

    def load_ticks(self, keys: Iterable[str]) -> pd.DataFrame:
        frames = []
        for key in keys:
            p = self.ticks_dir / f"{key}.parquet"
            if p.is_file():
                frames.append(pd.read_parquet(p))
        return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def run_records(
    scenario: int,
    controller: str,
    h: str,
    network: str,
    outputs: Iterable[RunOutput],
    map_name: str = "",
    demand: Demand | None = None,
) -> list[Record]:
    """Each finished run's key, its row of runs.parquet and its tick columns (None if failed);
    ``demand``: the generated junction's, whose day each row names (its demand seed)."""
    records = []
    for out in outputs:
        s = out.summary
        row: dict[str, Any] = {
            "map": map_name,
            "scenario": scenario,
            "controller": controller,
            "seed": out.seed,
            "config_hash": h,
            "network": network,
            "sumo_version": s.sumo_version,
            "demand_seed": day_seed(demand, out.seed),
            "status": "failed" if s.failed else "ok",
            "error": s.error if s.failed else "",
        }
        row.update(out.metrics)
        row.update(decide_s=out.decide_s, light_decisions=out.decisions)
        if not s.failed:
            row.update({f"trip_{k}": v for k, v in s.truth.items()})
            row["end_time"] = s.end_time
            row["retried"] = s.retried
            row["truncated"] = s.truncated  # cut at max_time before the network was empty
            row.update({f"event_{k}": v for k, v in s.events.items()})
        ticks = None
        if out.ticks:
            n = len(out.ticks["tick"])
            ticks = {
                "map": np.full(n, map_name, object),
                "scenario": np.full(n, scenario, np.int64),
                "controller": np.full(n, controller, object),
                "seed": np.full(n, out.seed, np.int64),
                **out.ticks,
            }
        records.append((run_key(scenario, controller, out.seed, h, map_name), row, ticks))
    return records
