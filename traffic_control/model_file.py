"""The traffic model's TOML files (configs/models/*.toml): read into a validated `ModelSpec`,
written back with floats that read back bit for bit."""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from sumo_bridge.resources import config_dir
from traffic_control.model import ModelSpec, model_from_dict

CONFIG_DIR = config_dir("models")
PAPER_MODEL = CONFIG_DIR / "paper.toml"


def read_toml(path: str | Path, what: str, error: type[ValueError] = ValueError) -> dict[str, Any]:
    """A TOML file as a dict; a missing file (FileNotFoundError) or bad TOML (``error``) is an
    error naming the file."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError as err:
        raise FileNotFoundError(f"{what} file not found: {path}") from err
    except tomllib.TOMLDecodeError as err:
        raise error(f"{path}: not valid TOML: {err}") from err


def load_model(path: str | Path = PAPER_MODEL) -> ModelSpec:
    """Reads a model TOML file into a validated `ModelSpec`; errors name the file and field."""
    data = read_toml(path, "model")
    try:
        return model_from_dict(data)
    except (KeyError, ValueError) as err:
        raise type(err)(f"{path}: {err.args[0] if err.args else err}") from err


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
