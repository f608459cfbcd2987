"""Small helpers shared by the entry points: model files (TOML) and published trace files (CSV)."""

from __future__ import annotations

import csv
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aifjax.traffic.controller import Controller, get_controller
from aifjax.traffic.model import ModelSpec, model_from_dict
from aifjax.traffic.rule_based import RuleBasedParams

REPO_ROOT = Path(__file__).resolve().parents[1]
PAPER_MODEL = REPO_ROOT / "configs" / "models" / "paper.toml"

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


def load_model(path: str | Path = PAPER_MODEL) -> ModelSpec:
    """Reads a model TOML file into a validated `ModelSpec`; errors name the file and field."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError as err:
        raise FileNotFoundError(f"model file not found: {path}") from err
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path}: not valid TOML: {err}") from err
    try:
        return model_from_dict(data)
    except (KeyError, ValueError) as err:
        raise type(err)(f"{path}: {err.args[0] if err.args else err}") from err


def controller_and_params(
    name: str, model_path: str | Path = PAPER_MODEL
) -> tuple[Controller, Any]:
    """The controller ``name`` built with its mode's settings from the model file, and its params.

    AIF controllers take the file's `TrafficModel`; the rule-based ones `RuleBasedParams()`. The
    DQN's params are a trained checkpoint, not a model file, so it is refused here.
    """
    if name in ("rule_based", "rule_based_fixed"):
        return get_controller(name), RuleBasedParams()
    if name not in ("aif_reference", "aif"):
        raise ValueError(
            f"controller {name!r} has no params in a model file (use rule_based, "
            "rule_based_fixed, aif_reference or aif)"
        )
    spec = load_model(model_path)
    if name == "aif_reference":
        return get_controller(name, horizon=spec.reference.horizon), spec.model
    p = spec.paper
    options = dict(horizon=p.horizon, depth=p.depth, rescale=p.rescale, mi_estimator=p.mi_estimator)
    return get_controller(name, **options), spec.model


def _toml_value(value: Any, indent: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"cannot write non-finite number {v!r} to TOML")
        return repr(v)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        if value and isinstance(value[0], list | tuple | np.ndarray):
            inner = indent + "    "
            rows = "".join(f"{inner}{_toml_value(v, inner)},\n" for v in value)
            return "[\n" + rows + indent + "]"
        return "[" + ", ".join(_toml_value(v, indent) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def dumps_toml(data: Mapping[str, Any], _prefix: str = "") -> str:
    """Writes nested dicts of numbers, strings, bools and (nested) lists as TOML, floats by repr so
    that they read back bit for bit."""
    lines: list[str] = []
    tables: list[tuple[str, Mapping[str, Any]]] = []
    for key, value in data.items():
        if isinstance(value, Mapping):
            tables.append((key, value))
        else:
            lines.append(f"{key} = {_toml_value(value, '')}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for key, value in tables:
        name = f"{_prefix}.{key}" if _prefix else key
        body = dumps_toml(value, name)
        out += f"\n[{name}]\n" + body
    return out


def write_model(path: str | Path, data: Mapping[str, Any]) -> None:
    """Validates ``data`` as a model dict and writes it as TOML."""
    model_from_dict(data)
    Path(path).write_text(dumps_toml(data))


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
            for column in (
                "scenario",
                "seed",
                "phase",
                "vehicles_NS",
                "vehicles_EW",
                "observed_NS",
                "observed_EW",
                "bus_count_NS",
                "bus_count_EW",
            ):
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
