"""The published implementation's per-tick trace files (CSV, SPEC 6.2): parsed, checked, padded."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# SPEC 6.2: phase codes in the published traces.
PHASE_NS_GREEN = 0
PHASE_EW_GREEN = 2
PHASE_OF_ACTION = (PHASE_NS_GREEN, PHASE_EW_GREEN)

TRACE_COLUMNS = (
    "scenario",
    "controller",
    "seed",
    "ttime",
    "North_CO2",
    "East_CO2",
    "vehicles_NS",
    "vehicles_EW",
    "observed_NS",
    "observed_EW",
    "bus_count_NS",
    "bus_count_EW",
    "phase",
    "idle_time_NS",
    "idle_time_EW",
)
_NUMERIC = tuple(c for c in TRACE_COLUMNS if c != "controller")
_INTEGER = tuple(c for c in _NUMERIC if c != "ttime" and "CO2" not in c and "idle" not in c)


@dataclass(frozen=True)
class TraceRun:
    """One seed's rows of a published trace file, in time order (SPEC 6.2)."""

    scenario: int
    controller: str
    seed: int
    time: np.ndarray  # (T,)
    co2: np.ndarray  # (T, 2) mg/s, (NS, EW)
    vehicles: np.ndarray  # (T, 2) true counts
    observed: np.ndarray  # (T, 2) noisy counts
    bus: np.ndarray  # (T, 2)
    phase: np.ndarray  # (T,) published phase code
    idle: np.ndarray  # (T, 2)
    rows: np.ndarray  # (T,) 1-based data row number in the file (header is row 0)


def read_traces(path: str | Path) -> list[TraceRun]:
    """Parses a published trace CSV into runs by (scenario, controller, seed), in file order.

    A missing column, an empty or non-numeric value, a phase other than 0 or 2, or ticks not
    strictly increasing within a run raises ValueError naming the file and data row.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"trace file not found: {path}")
    runs: dict[tuple[int, str, int], dict[str, list]] = {}
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        header = reader.fieldnames or []
        missing = [c for c in TRACE_COLUMNS if c not in header]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)} in the header")
        for row_number, row in enumerate(reader, start=1):
            values: dict[str, float] = {}
            for column in _NUMERIC:
                text = row.get(column)
                try:
                    values[column] = float(text)  # type: ignore[arg-type]
                except (TypeError, ValueError):
                    raise ValueError(
                        f"{path}: row {row_number}: column {column!r} is not a number: {text!r}"
                    ) from None
                if not math.isfinite(values[column]):
                    raise ValueError(
                        f"{path}: row {row_number}: column {column!r} is not finite: {text!r}"
                    )
            for column in _INTEGER:
                if values[column] != int(values[column]) or values[column] < 0:
                    raise ValueError(
                        f"{path}: row {row_number}: column {column!r} must be a non-negative "
                        f"integer, got {row[column]!r}"
                    )
            if values["phase"] not in PHASE_OF_ACTION:
                raise ValueError(
                    f"{path}: row {row_number}: phase must be {PHASE_NS_GREEN} (NS green) or "
                    f"{PHASE_EW_GREEN} (EW green), got {row['phase']!r}"
                )
            run_key = (int(values["scenario"]), row["controller"], int(values["seed"]))
            run = runs.setdefault(run_key, {"rows": [], "values": []})
            if run["values"] and values["ttime"] <= run["values"][-1]["ttime"]:
                raise ValueError(
                    f"{path}: row {row_number}: ticks out of order for seed {run_key[2]}: "
                    f"ttime {values['ttime']} after {run['values'][-1]['ttime']}"
                )
            run["rows"].append(row_number)
            run["values"].append(values)
    if not runs:
        raise ValueError(f"{path}: no data rows")

    def col(vals: list[dict[str, float]], *names: str) -> np.ndarray:
        arr = np.array([[v[n] for n in names] for v in vals], dtype=np.float64)
        return arr[:, 0] if len(names) == 1 else arr

    out = []
    for (scenario, controller, seed), run in runs.items():
        vals = run["values"]
        out.append(
            TraceRun(
                scenario=scenario,
                controller=controller,
                seed=seed,
                time=col(vals, "ttime"),
                co2=col(vals, "North_CO2", "East_CO2"),
                vehicles=col(vals, "vehicles_NS", "vehicles_EW").astype(np.int64),
                observed=col(vals, "observed_NS", "observed_EW").astype(np.int64),
                bus=col(vals, "bus_count_NS", "bus_count_EW").astype(np.int64),
                phase=col(vals, "phase").astype(np.int64),
                idle=col(vals, "idle_time_NS", "idle_time_EW"),
                rows=np.asarray(run["rows"], dtype=np.int64),
            )
        )
    return out


def stack_runs(runs: list[TraceRun]) -> dict[str, np.ndarray]:
    """Pads runs to a common length: arrays (R, T, ...) plus ``valid`` (R, T) bool."""
    num_ticks = max(len(r.time) for r in runs)
    num_runs = len(runs)
    out = {
        "count": np.zeros((num_runs, num_ticks, 2), np.int64),
        "co2": np.zeros((num_runs, num_ticks, 2), np.float64),
        "bus": np.zeros((num_runs, num_ticks, 2), np.int64),
        "phase": np.zeros((num_runs, num_ticks), np.int64),
        "valid": np.zeros((num_runs, num_ticks), bool),
    }
    for i, r in enumerate(runs):
        n = len(r.time)
        out["count"][i, :n] = r.observed
        out["co2"][i, :n] = r.co2
        out["bus"][i, :n] = r.bus
        out["phase"][i, :n] = r.phase
        out["valid"][i, :n] = True
    return out
