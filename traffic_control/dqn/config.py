"""The DQN's configuration (SPEC 7) and its training protocol: configs/models/dqn.toml.

Both tables are frozen msgspec Structs decoded by the config layer (sumo_bridge.config), so a wrong
type, a value out of range or an unknown field is a `ConfigError` naming the file and the field
(`dqn.gamma`). Constructing a `DQNConfig` in Python is validated the same way.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import msgspec

from sumo_bridge.config import ConfigError, decode, read_toml
from sumo_bridge.resources import config_dir

DEFAULT_CONFIG = config_dir("models", "dqn.toml")
SCENARIOS = ("S1", "S2", "S3", "S4")

Positive = Annotated[int, msgspec.Meta(ge=1)]
Unit = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]


DQNConfigError = ConfigError  # the old name


class _Fields(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    hidden: Annotated[tuple[Positive, ...], msgspec.Meta(min_length=1)] = (128, 128)
    buffer_capacity: Positive = 50_000
    batch_size: Positive = 64
    learning_starts: Positive = 64  # updates begin once the buffer holds this many transitions
    learning_rate: Annotated[float, msgspec.Meta(gt=0.0)] = 1e-3
    gamma: Annotated[float, msgspec.Meta(ge=0.0, lt=1.0)] = 0.99
    target_sync: Positive = 360  # copy online -> target every this many updates
    eps_start: Unit = 1.0
    eps_end: Unit = 0.05
    eps_decay_fraction: Unit = 0.1  # epsilon reaches eps_end after round(this x episodes)
    reward_idle: float = 1.0
    reward_co2: float = 1e-4
    reward_bus: float = 0.5
    max_time: Annotated[float, msgspec.Meta(gt=0.0)] = 4000.0  # episodes are cut here, s


class DQNConfig(_Fields, frozen=True):
    """DQN hyperparameters; the defaults are SPEC 7. Hashable, so it is a static jit argument."""

    def __post_init__(self) -> None:
        # Direct construction is checked against the same annotations as the TOML (the base
        # class has no __post_init__, so this does not recurse).
        decode(msgspec.structs.asdict(self), _Fields, "DQNConfig")
        for name in self.__struct_fields__:
            value = getattr(self, name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ConfigError(f"DQNConfig: {name} must be finite, got {value!r}")
        if self.learning_starts > self.buffer_capacity:
            raise ConfigError(
                f"DQNConfig: learning_starts ({self.learning_starts}) exceeds buffer_capacity "
                f"({self.buffer_capacity})"
            )

    def replace(self, **changes: Any) -> DQNConfig:
        return msgspec.structs.replace(self, **changes)


def config_to_dict(cfg: msgspec.Struct) -> dict[str, Any]:
    """A config Struct (DQNConfig, or another learner's) as plain JSON/TOML values (tuples become
    lists): what a checkpoint records."""
    return {
        k: list(v) if isinstance(v, tuple) else v for k, v in msgspec.structs.asdict(cfg).items()
    }


def config_from_dict(table: Any, source: str = "DQN config") -> DQNConfig:
    """A `DQNConfig` from a flat mapping (the `[dqn]` table); missing keys take SPEC 7's values."""
    return decode(table, DQNConfig, source)


class Episodes(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Training episodes per scenario; a protocol gives all four."""

    S1: Positive
    S2: Positive
    S3: Positive
    S4: Positive


PAPER_EPISODES = Episodes(S1=1000, S2=500, S3=1000, S4=500)


class TrainingProtocol(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The `[training]` table: how closedloop.training runs the episodes."""

    network: str = "paper"  # scenario in configs/scenarios/; S1-S4 pick the disturbances
    seed_base: int = 42000  # episode e uses SUMO and sensor seed seed_base + e
    init_seed: int = 0  # root key of the network initialisation and the exploration
    checkpoint_every: Positive = 10  # episodes between resumable checkpoints
    episodes: Episodes = PAPER_EPISODES

    def episodes_for(self, scenario: str) -> int:
        if scenario not in SCENARIOS:
            raise ConfigError(f"scenario must be one of {', '.join(SCENARIOS)}, got {scenario!r}")
        return getattr(self.episodes, scenario)

    def replace(self, **changes: Any) -> TrainingProtocol:
        return msgspec.structs.replace(self, **changes)


class _ModelFile(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    dqn: DQNConfig = msgspec.field(default_factory=DQNConfig)
    training: TrainingProtocol = msgspec.field(default_factory=TrainingProtocol)


def load_config(path: str | Path = DEFAULT_CONFIG) -> tuple[DQNConfig, TrainingProtocol]:
    """(`[dqn]` as DQNConfig, `[training]` as TrainingProtocol) of a DQN model TOML."""
    spec = decode(read_toml(path, "DQN model"), _ModelFile, str(path))
    return spec.dqn, spec.training
