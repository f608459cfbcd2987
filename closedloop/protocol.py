"""Sweep protocols (traffic_control/configs/sweeps/*.toml) as a frozen, validated msgspec Struct.

Everything a sweep reads from its protocol is checked here, before any simulation starts; an error
is a `sumo_bridge.config.ConfigError` "source: field: what" (`SweepConfigError` is its old name).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from sumo_bridge.config import ConfigError, decode, fail, read_toml
from sumo_bridge.resources import config_dir, resolve

SWEEP_DIR = config_dir("sweeps")
RESULTS_DIR = Path("results")  # outputs, under the current folder
SCENARIO_NUMBERS = (0, 1, 2, 3, 4)  # S0: clean detectors, no disturbance (RESCO's protocol)

Positive = Annotated[int, msgspec.Meta(ge=1)]
ScenarioNumber = Annotated[int, msgspec.Meta(ge=0, le=4)]


SweepConfigError = ConfigError  # the old name


class SweepConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    name: str
    scenarios: Annotated[tuple[ScenarioNumber, ...], msgspec.Meta(min_length=1)]  # S0-S4
    controllers: Annotated[tuple[str, ...], msgspec.Meta(min_length=1)]
    seeds: tuple[int, ...]  # in the TOML: "A-B" (inclusive), one integer or a list
    workers: Positive
    chunk: Positive  # seeds per job (a Ray task); runs are written one by one as they end
    # The paper's junction: a scenario name in configs/scenarios/ or a path to a scenario TOML.
    network: str = "paper"
    # Network maps instead (names in configs/scenarios/resco/, or scenario paths); when given,
    # `network` is not used and every map runs every scenario, controller and seed.
    maps: tuple[str, ...] = ()
    # Controllers that run only on some of the maps (e.g. a learner where a checkpoint is
    # shipped): controller -> its maps; the others run on every map.
    only_maps: dict[str, tuple[str, ...]] = {}
    model: str = "configs/models/paper.toml"  # AIF model TOML
    dqn_checkpoints: str = "checkpoints/dqn"  # one checkpoint per scenario, dqn_S<N>.ckpt
    net_file: str | None = None  # user-provided network (--net), with routes
    route_file: str | None = None
    signals_file: str | None = None  # a user network's signal protocol (--signals)
    # A guard, not part of the protocol: runs end when the network is empty (about 3,650 s); a
    # policy that gridlocks the junction (no teleports) is cut here and marked truncated.
    max_time: Annotated[float, msgspec.Meta(gt=0)] = 4000.0
    # Decide as soon as this many of the `workers` rows have a fresh tick, while the others step
    # on (SumoPool.tick); 0 = lockstep. Results are the same either way, only the speed differs.
    min_ready: Annotated[int, msgspec.Meta(ge=0)] = 0
    # The generated junction's demand: one fixed day for every seed ("fixed", the paper's), a
    # fresh day per run seed ("per_seed"; sumo_bridge.generate.day_seed), or None: the scenario's.
    days: Literal["fixed", "per_seed"] | None = None

    def runs_on(self, controller: str, map_name: str) -> bool:
        """Whether ``controller`` runs on ``map_name`` (always on the junction and user maps)."""
        maps = self.only_maps.get(controller)
        return maps is None or not map_name or map_name not in self.maps or map_name in maps

    def replace(self, **changes: Any) -> SweepConfig:
        """A copy with ``changes``, validated like the TOML."""
        return parse_sweep({**self.to_dict(), **changes}, "<sweep>")

    def to_dict(self) -> dict[str, Any]:
        return msgspec.structs.asdict(self)


def parse_seeds(value: Any, source: str = "<seeds>") -> tuple[int, ...]:
    """'A-B' (inclusive), a single integer, or a list of integers; never empty."""
    shape_error = ConfigError(f"{source}: seeds must be 'A-B', an integer or a list, got {value!r}")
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
            raise ConfigError(
                f"{source}: seeds must look like 'A-B' or 'N', got {value!r}"
            ) from err
    elif isinstance(value, list | tuple) and all(type(x) is int for x in value):
        seeds = list(value)
    else:
        raise shape_error
    if not seeds:
        raise ConfigError(f"{source}: the seed range {value!r} is empty")
    if any(s < 0 for s in seeds):
        raise ConfigError(f"{source}: seeds must be >= 0, got {value!r}")
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"{source}: seeds repeat in {value!r}")
    return tuple(seeds)


def parse_sweep(table: dict[str, Any], source: str = "<sweep>") -> SweepConfig:
    """A protocol table (a parsed TOML) as a `SweepConfig`; errors name ``source`` and the field."""
    table = dict(table)
    if "seeds" in table:
        table["seeds"] = parse_seeds(table["seeds"], f"{source}: seeds")
    cfg = decode(table, SweepConfig, source)
    if cfg.min_ready > cfg.workers:
        raise fail(source, "min_ready", f"{cfg.min_ready} cannot exceed workers ({cfg.workers})")
    if (cfg.net_file is None) != (cfg.route_file is None):
        field = "route_file" if cfg.route_file is None else "net_file"
        raise fail(source, field, "--net and --routes (net_file and route_file) go together")
    return cfg


def load_sweep(path: str | Path) -> SweepConfig:
    """Reads a sweep TOML (a path, or a name in configs/sweeps/)."""
    p = Path(path)
    if not p.suffix and not p.exists():
        p = SWEEP_DIR / f"{path}.toml"
    return parse_sweep(read_toml(p, "sweep config"), str(p))


def resolve_path(path: str | Path) -> Path:
    """A protocol's path (`sumo_bridge.resources.resolve`: the current folder, then the
    package data)."""
    return resolve(path)
