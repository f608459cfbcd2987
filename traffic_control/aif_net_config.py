"""The settings of the network AIF controllers (configs/models/aif_net.toml): [fit], [model],
[online] as frozen msgspec Structs decoded by the config layer (sumo_bridge.config), so a wrong
type, a value out of range or an unknown field is a `ConfigError` naming the file and the field
(`model.horizon`)."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from sumo_bridge.config import ConfigError, decode, fail, read_toml
from sumo_bridge.resources import config_dir

DEFAULT_CONFIG = config_dir("models", "aif_net.toml")
FEATURES = ("count", "queue", "approach", "wait")

Positive = Annotated[int, msgspec.Meta(ge=1)]
NonNeg = Annotated[float, msgspec.Meta(ge=0.0)]
Feature = Literal["count", "queue", "approach", "wait"]


AifNetConfigError = ConfigError  # the old name


class FitSettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    behaviour: Literal["max_pressure", "fixed_time"] = "max_pressure"
    seeds: Annotated[tuple[int, ...], msgspec.Meta(min_length=1)] = (1001, 1002, 1003)
    levels: Annotated[int, msgspec.Meta(ge=2, le=32)] = 6
    features: Annotated[tuple[Feature, ...], msgspec.Meta(min_length=1)] = ("queue", "wait")
    label: Feature = "queue"
    bins: Literal["quantile"] | tuple[float, ...] = "quantile"
    prior: Annotated[float, msgspec.Meta(gt=0.0)] = 0.5
    pooled_prior: NonNeg = 10.0
    ridge: NonNeg = 0.25
    min_samples: Annotated[int, msgspec.Meta(ge=2)] = 8
    duration_s: NonNeg = 0.0


class ModelSettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    pref_mean: tuple[float, ...] | None = None
    pref_cov_scale: Annotated[float, msgspec.Meta(gt=0.0)] = 1.0
    lam: NonNeg = 0.5
    gamma: Annotated[float, msgspec.Meta(gt=0.0, le=1.0)] = 0.99
    horizon: Annotated[int, msgspec.Meta(ge=1, le=1000)] = 8
    depth: Annotated[int, msgspec.Meta(ge=1, le=4)] = 1
    weights: Literal["load", "equal"] = "load"
    mi_estimator: Literal["kl", "bhattacharyya", "mean"] = "kl"


class OnlineSettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    strength: Annotated[float, msgspec.Meta(gt=0.0)] = 50.0
    lr: NonNeg = 0.25
    forget: Annotated[float, msgspec.Meta(gt=0.0, le=1.0)] = 0.999


class AifNetSettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    fit: FitSettings = msgspec.field(default_factory=FitSettings)
    model: ModelSettings = msgspec.field(default_factory=ModelSettings)
    online: OnlineSettings = msgspec.field(default_factory=OnlineSettings)

    def replace(self, **tables: Any) -> AifNetSettings:
        """A copy with fields of the named tables changed: ``replace(fit={"levels": 4})``."""
        data = settings_dict(self)
        for table, fields in tables.items():
            data[table] = {**data[table], **fields}
        return settings_from_dict(data, "AifNetSettings.replace")


def _check(s: AifNetSettings, source: str) -> AifNetSettings:
    fit, model = s.fit, s.model
    if len(set(fit.features)) != len(fit.features):
        raise fail(source, "fit.features", f"has duplicates: {list(fit.features)}")
    if fit.bins != "quantile":
        edges = fit.bins
        if len(edges) != fit.levels + 1 or any(b <= a for a, b in itertools.pairwise(edges)):
            raise fail(
                source, "fit.bins",
                f"must be 'quantile' or {fit.levels + 1} strictly increasing edges (levels + 1), "
                f"got {list(edges)}",
            )  # fmt: skip
    if model.pref_mean is not None and len(model.pref_mean) != len(fit.features):
        raise fail(
            source, "model.pref_mean",
            f"needs one value per feature ({len(fit.features)}), got {list(model.pref_mean)}",
        )  # fmt: skip
    if model.depth > model.horizon:
        raise fail(source, "model.depth", f"{model.depth} exceeds model.horizon ({model.horizon})")
    return s


def settings_from_dict(table: Any, source: str = "aif_net settings") -> AifNetSettings:
    return _check(decode(table, AifNetSettings, source), source)


def settings_dict(s: AifNetSettings) -> dict[str, Any]:
    """Plain JSON values (tuples as lists): what a fitted model file records."""
    return msgspec.json.decode(msgspec.json.encode(s))


def load_settings(path: str | Path = DEFAULT_CONFIG) -> AifNetSettings:
    """The settings of an aif_net TOML; errors name the file and the field."""
    return settings_from_dict(read_toml(path, "aif_net settings"), str(path))
