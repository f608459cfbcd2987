"""The config layer: TOML files decoded into msgspec Structs, and one error type.

Every config the project reads (scenarios, disturbance sets, sweep protocols, model files, the
DQN, IDQN and aif_net settings) goes through `read_toml` and `decode`; a malformed one is a
`ConfigError` whose message reads "file: field: what" (the field as a dotted path,
`network.edges[0].from`). msgspec checks the types, ranges, required and unknown keys as it
decodes; what a type cannot say (references between tables, files on disk) is checked by the
loader after decoding, raising `fail(source, field, what)`.

This module is the lowest layer (sumo_bridge imports no JAX), so every package may use it.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any, TypeVar

import msgspec

T = TypeVar("T")

_AT = re.compile(r"(.*) - at `\$\.?(.*)`", re.DOTALL)  # msgspec's "<what> - at `$.<field>`"


class ConfigError(ValueError):
    """A config is malformed or missing; the message reads "file: field: what" (the three parts
    are kept as attributes when known, so a caller may say them its own way, e.g. as a flag)."""

    source: str = ""
    field: str = ""
    what: str = ""


class MissingConfig(ConfigError, FileNotFoundError):
    """A config file that does not exist (also a FileNotFoundError)."""


def fail(source: str, field: str, what: str) -> ConfigError:
    """The error "source: field: what" (no field: "source: what")."""
    err = ConfigError(f"{source}: {field}: {what}" if field else f"{source}: {what}")
    err.source, err.field, err.what = source, field, what
    return err


def read_toml(path: str | Path, what: str = "config") -> dict[str, Any]:
    """A TOML file as a dict; a missing file or invalid TOML is a ConfigError naming the file."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise MissingConfig(f"{path}: {what} file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder, not a {what} file") from None
    except OSError as err:
        raise ConfigError(f"{path}: cannot read the {what} file: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None


def decode(table: Any, kind: type[T], source: str, at: str = "") -> T:
    """``table`` as the msgspec type ``kind`` (strict: no int for a bool, no str for a number).

    ``at``: the dotted path of ``table`` inside the file, prefixed to the field in errors. A
    ValidationError (a type, a range, a missing or unknown key, or a ValueError raised by a
    Struct's ``__post_init__``) is a ConfigError "source: field: what"."""
    try:
        return msgspec.convert(table, kind, strict=True)
    except msgspec.ValidationError as err:
        m = _AT.fullmatch(str(err))
        what, field = (m[1], m[2]) if m else (str(err), "")
        if at:
            field = f"{at}.{field}" if field and not field.startswith("[") else at + field
        raise fail(source, field, what) from None
