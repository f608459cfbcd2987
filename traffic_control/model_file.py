"""The traffic model's TOML files (configs/models/*.toml): read through the config layer
(sumo_bridge.config) into a validated `ModelSpec`, written back with floats that read back bit for
bit."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from sumo_bridge.config import read_toml
from sumo_bridge.resources import config_dir
from traffic_control.model import ModelSpec, model_from_dict

CONFIG_DIR = config_dir("models")
PAPER_MODEL = CONFIG_DIR / "paper.toml"


def load_model(path: str | Path = PAPER_MODEL) -> ModelSpec:
    """Reads a model TOML file into a validated `ModelSpec`; errors (ConfigError) name the file
    and field."""
    return model_from_dict(read_toml(path, "model"), str(path))


def plain(value: Any) -> Any:
    """Numpy arrays and scalars inside nested dicts and lists as plain Python, for a TOML writer."""
    if isinstance(value, Mapping):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    return value


def dumps_toml(data: Mapping[str, Any]) -> str:
    """TOML text of nested dicts of numbers, strings, bools and lists (floats by repr)."""
    return tomli_w.dumps(plain(data))


def write_model(path: str | Path, data: Mapping[str, Any]) -> None:
    """Validates ``data`` as a model dict and writes it as TOML."""
    model_from_dict(data)
    Path(path).write_text(dumps_toml(data))
