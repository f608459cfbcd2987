"""Sweep protocols (configs/sweeps/*.toml) loaded into a frozen, validated dataclass.

Everything a sweep needs is checked here, before any simulation starts (issue 6): scenario
numbers, controller names, the seed range, worker and batch counts, and the files it reads.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parents[1]
SWEEP_DIR = REPO_ROOT / "configs" / "sweeps"
SCENARIO_NUMBERS = (1, 2, 3, 4)


class SweepConfigError(ValueError):
    """A sweep protocol is malformed; the message names the source and the field."""


@dataclass(frozen=True)
class SweepConfig:
    name: str
    network: str  # scenario name in configs/scenarios/ or a path to a scenario TOML
    scenarios: tuple[int, ...]  # disturbance sets S1-S4
    controllers: tuple[str, ...]
    seeds: tuple[int, ...]
    workers: int
    chunk: int  # seeds per job (a Ray task); runs are written one by one as they end
    model: str  # AIF model TOML
    dqn_checkpoints: str  # folder with one checkpoint per scenario
    net_file: str | None = None  # user-provided network (--net), with routes
    route_file: str | None = None
    # A guard, not part of the protocol: runs end when the network is empty (about 3,650 s); a
    # policy that gridlocks the junction (no teleports) is cut here and marked truncated.
    max_time: float = 4000.0
    # Decide as soon as this many of the `workers` rows have a fresh tick, while the others step
    # on (SumoPool.tick); 0 = lockstep. Results are the same either way, only the speed differs.
    min_ready: int = 0

    def replace(self, **changes: Any) -> SweepConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def parse_seeds(value: Any, source: str = "<seeds>") -> tuple[int, ...]:
    """'A-B' (inclusive), a single integer, or a list of integers; never empty."""
    shape_error = SweepConfigError(
        f"{source}: seeds must be 'A-B', an integer or a list, got {value!r}"
    )
    if isinstance(value, bool):
        raise shape_error
    if isinstance(value, int):
        seeds: list[int] = [value]
    elif isinstance(value, str):
        text = value.strip()
        try:
            if "-" in text:
                first, last = (int(x) for x in text.split("-", 1))
                seeds = list(range(first, last + 1))
            else:
                seeds = [int(text)]
        except ValueError as err:
            raise SweepConfigError(
                f"{source}: seeds must look like 'A-B' or 'N', got {value!r}"
            ) from err
    elif isinstance(value, list) and all(type(x) is int for x in value):
        seeds = list(value)
    else:
        raise shape_error
    if not seeds:
        raise SweepConfigError(f"{source}: the seed range {value!r} is empty")
    if any(s < 0 for s in seeds):
        raise SweepConfigError(f"{source}: seeds must be >= 0, got {value!r}")
    if len(set(seeds)) != len(seeds):
        raise SweepConfigError(f"{source}: seeds repeat in {value!r}")
    return tuple(seeds)


def _require(table: dict, key: str, kind: type | tuple, source: str) -> Any:
    if key not in table:
        raise SweepConfigError(f"{source}: missing field {key!r}")
    value = table[key]
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
        raise SweepConfigError(f"{source}: field {key!r} has the wrong type ({value!r})")
    return value


def parse_sweep(table: dict, source: str = "<sweep>") -> SweepConfig:
    known = {f.name for f in dataclasses.fields(SweepConfig)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise SweepConfigError(f"{source}: unknown field(s) {', '.join(unknown)}")
    scenarios = tuple(_require(table, "scenarios", list, source))
    bad = [s for s in scenarios if s not in SCENARIO_NUMBERS]
    if not scenarios or bad:
        raise SweepConfigError(
            f"{source}: scenarios must be a non-empty list drawn from 1-4, got {list(scenarios)}"
        )
    controllers = tuple(_require(table, "controllers", list, source))
    if not controllers or not all(isinstance(c, str) for c in controllers):
        raise SweepConfigError(f"{source}: controllers must be a non-empty list of names")
    for key in ("workers", "chunk"):
        if _require(table, key, int, source) < 1:
            raise SweepConfigError(f"{source}: {key} must be >= 1, got {table[key]}")
    min_ready = table.get("min_ready", 0)
    if isinstance(min_ready, bool) or not isinstance(min_ready, int) or min_ready < 0:
        raise SweepConfigError(f"{source}: min_ready must be an integer >= 0, got {min_ready!r}")
    if min_ready > table["workers"]:
        raise SweepConfigError(
            f"{source}: min_ready ({min_ready}) cannot exceed workers ({table['workers']})"
        )
    max_time = table.get("max_time", 4000.0)
    if isinstance(max_time, bool) or not isinstance(max_time, int | float) or max_time <= 0:
        raise SweepConfigError(f"{source}: max_time must be a positive number, got {max_time!r}")
    return SweepConfig(
        max_time=float(max_time),
        min_ready=min_ready,
        name=_require(table, "name", str, source),
        network=_require(table, "network", str, source),
        scenarios=scenarios,
        controllers=controllers,
        seeds=parse_seeds(_require(table, "seeds", (str, int, list), source), f"{source}: seeds"),
        workers=table["workers"],
        chunk=table["chunk"],
        model=_require(table, "model", str, source),
        dqn_checkpoints=_require(table, "dqn_checkpoints", str, source),
        net_file=table.get("net_file"),
        route_file=table.get("route_file"),
    )


def load_sweep(path: str | Path) -> SweepConfig:
    """Reads a sweep TOML (a path, or a name in configs/sweeps/)."""
    p = Path(path)
    if not p.suffix and not p.exists():
        p = SWEEP_DIR / f"{path}.toml"
    if not p.is_file():
        raise SweepConfigError(f"sweep config not found: {path}")
    with p.open("rb") as f:
        try:
            table = tomllib.load(f)
        except tomllib.TOMLDecodeError as err:
            raise SweepConfigError(f"{p}: not valid TOML: {err}") from err
    return parse_sweep(table, str(p))


def resolve_path(path: str) -> Path:
    p = Path(path)
    return p if p.is_absolute() else REPO_ROOT / p


def config_hash(*parts: Any) -> str:
    """A short, stable hash of JSON-serialisable parts (sorted keys)."""
    blob = json.dumps(parts, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:12]
