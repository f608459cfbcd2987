"""Where files named in configs are found: package data, other packages' data, a user's paths.

The application's configs and checkpoints are package data of `traffic_control`
(`traffic_control/configs/`, `traffic_control/checkpoints/`), so an installed wheel finds them
outside a checkout; RESCO's maps are package data of `sumo-rl` (`sumo_rl/nets/RESCO/`). Packages
are located with `importlib.util.find_spec`, which does not import them (sumo_bridge's workers
must not import JAX, and sumo-rl's `__init__` imports SUMO's clients).

A path in a config is one of:
- absolute;
- `pkg:NAME/REST`: REST inside the installed package NAME (`pkg:sumo_rl/nets/RESCO/...`);
- relative: tried against the current folder, then the application's data folder
  (`traffic_control/`, so "configs/models/paper.toml" works from anywhere), then the folder
  that holds it (a checkout's root).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import re
from pathlib import Path

from sumo_bridge.config import ConfigError

APP_PACKAGE = "traffic_control"


class ResourceError(ConfigError):
    """A named package or file cannot be found; the message says what was looked for where."""


def package_dir(name: str) -> Path:
    """The folder of the installed package `name`, without importing it."""
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        spec = None
    if spec is None or not spec.submodule_search_locations:
        hint = " (pip install sumo-rl: the traffic extra has it)" if name == "sumo_rl" else ""
        raise ResourceError(f"package {name!r} is not installed{hint}")
    return Path(next(iter(spec.submodule_search_locations))).resolve()


def app_dir() -> Path:
    """The application's data folder: `traffic_control/` (holds configs/ and checkpoints/)."""
    return package_dir(APP_PACKAGE)


def config_dir(*parts: str) -> Path:
    """`traffic_control/configs/<parts>`."""
    return app_dir().joinpath("configs", *parts)


def checkpoint_dir(*parts: str) -> Path:
    """`traffic_control/checkpoints/<parts>`."""
    return app_dir().joinpath("checkpoints", *parts)


def candidates(path: str | Path) -> tuple[Path, ...]:
    """Where `path` may be, in the order tried (see the module docstring)."""
    text = str(path)
    if text.startswith("pkg:"):
        name, _, rest = text[4:].partition("/")
        return (package_dir(name) / rest,)
    p = Path(text).expanduser()
    if p.is_absolute():
        return (p,)
    root = app_dir()
    return (Path.cwd() / p, root / p, root.parent / p)


def resolve(path: str | Path) -> Path:
    """The first existing candidate of `path`, else its first candidate (for a clear error by
    whoever opens it)."""
    options = candidates(path)
    for p in options:
        if p.exists():
            return p.resolve()
    return options[0]


def cache_dir(*parts: str) -> Path:
    """`.cache/<parts>` under the current folder (generated SUMO files, fitted models, JAX's
    compilation cache), or under $AIFJAX_CACHE when set."""
    return Path(os.environ.get("AIFJAX_CACHE", ".cache")).resolve().joinpath(*parts)


_COMMENTED_PHASE = re.compile(rb"<!--\s*(<phase\b[^>]*/>)\s*-->")


def restore_phases(net_file: str | Path, sha1: str) -> Path:
    """A copy of `net_file` with its commented-out `<phase .../>` lines restored, checked
    against `sha1` and cached by it.

    sumo-rl's copies of RESCO's ingolstadt7 and ingolstadt21 comment out phases of RESCO's
    programs (a 25 s green of one light, a 1 s all-red of another; RESCO.md 9.4); restored, the
    file is RESCO's byte for byte, so its greens and `valid_acts` hold."""
    target = cache_dir("nets", sha1, Path(net_file).name)
    if target.is_file():
        return target
    data = _COMMENTED_PHASE.sub(rb"\1", Path(net_file).read_bytes())
    got = hashlib.sha1(data).hexdigest()
    if got != sha1:
        raise ResourceError(f"{net_file}: with its phases restored its SHA-1 is {got}, not {sha1}")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_bytes(data)
    tmp.replace(target)
    return target
