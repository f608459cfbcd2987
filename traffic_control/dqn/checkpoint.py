"""DQN checkpoints: a pytree and the config that produced it, as msgpack bytes, and back.

A checkpoint is a msgpack map {format, config (sorted JSON of the DQN config), meta (JSON), state
(flax state dict)}; checkpoints written before the split also carry a config hash, which nothing
reads. Restoring under another config is an error naming every differing field. Writing to disk
is the caller's (closedloop.training writes atomically); `load_policy` reads a file.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import flax.serialization
import jax
import jax.numpy as jnp
import numpy as np

from traffic_control.dqn.config import DEFAULT_CONFIG, DQNConfig, config_to_dict, load_config
from traffic_control.dqn.network import network_init

CHECKPOINT_FORMAT: str = "aifjax-dqn-checkpoint/1"


def checkpoint_to_bytes(cfg: DQNConfig, state: Any, meta: Mapping[str, Any] | None = None) -> bytes:
    """Serialise a pytree `state` with the config that produced it and JSON-able `meta`."""
    payload = {
        "format": CHECKPOINT_FORMAT,
        "config": json.dumps(config_to_dict(cfg), sort_keys=True),
        "meta": json.dumps(dict(meta or {}), sort_keys=True),
        "state": flax.serialization.to_state_dict(jax.device_get(state)),
    }
    return flax.serialization.msgpack_serialize(payload)


def _payload(data: bytes) -> dict[str, Any]:
    try:
        payload = flax.serialization.msgpack_restore(data)
    except Exception as err:
        raise ValueError(f"not a DQN checkpoint (msgpack decode failed: {err})") from err
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise ValueError(f"not a DQN checkpoint: format {found!r}, expected {CHECKPOINT_FORMAT!r}")
    return payload


def checkpoint_config(data: bytes) -> tuple[dict[str, Any], dict[str, Any]]:
    """(config dict, meta dict) stored in a checkpoint, without restoring its state."""
    payload = _payload(data)
    return json.loads(payload["config"]), json.loads(payload["meta"])


def checkpoint_from_bytes(cfg: DQNConfig, template: Any, data: bytes) -> tuple[Any, dict]:
    """Restore (state, meta) into the structure of `template`.

    Raises ValueError naming every field where the checkpoint's config differs from `cfg`, and
    when the stored arrays do not fit the template.
    """
    payload = _payload(data)
    stored = json.loads(payload["config"])
    current = config_to_dict(cfg)
    missing = "<missing>"
    differing = [
        f"{name} (checkpoint {stored.get(name, missing)!r}, current {current.get(name, missing)!r})"
        for name in sorted(set(stored) | set(current))
        if stored.get(name, missing) != current.get(name, missing)
    ]
    if differing:
        raise ValueError(
            "checkpoint was trained with a different DQN config; differing fields: "
            + "; ".join(differing)
        )
    try:
        state = flax.serialization.from_state_dict(template, payload["state"])
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"checkpoint state does not match the template: {err}") from err
    bad = [
        f"{jax.tree_util.keystr(path)}: checkpoint {np.shape(a)}, template {np.shape(b)}"
        for (path, a), b in zip(
            jax.tree_util.tree_flatten_with_path(state)[0], jax.tree.leaves(template), strict=True
        )
        if np.shape(a) != np.shape(b)
    ]
    if bad:
        raise ValueError("checkpoint array shapes do not match the template: " + "; ".join(bad))
    state = jax.tree.map(lambda a, b: jnp.asarray(a, dtype=jnp.asarray(b).dtype), state, template)
    return state, json.loads(payload["meta"])


def load_checkpoint(path: str | Path, cfg: DQNConfig, template: Any) -> tuple[Any, dict[str, Any]]:
    """(state, meta) of the checkpoint file `path`; a ValueError names the file."""
    try:
        return checkpoint_from_bytes(cfg, template, Path(path).read_bytes())
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from err


def load_policy_with_meta(
    path: str | Path, cfg: DQNConfig | None = None
) -> tuple[Any, dict[str, Any]]:
    """(network params, meta) of a policy checkpoint; it must have been trained under `cfg`
    (default: configs/models/dqn.toml), else ValueError naming the differing fields."""
    cfg = load_config(DEFAULT_CONFIG)[0] if cfg is None else cfg
    return load_checkpoint(path, cfg, network_init(jax.random.key(0), cfg))


def load_policy(path: str | Path, cfg: DQNConfig | None = None) -> Any:
    """The network params of a policy checkpoint (the `dqn` controller's params)."""
    return load_policy_with_meta(path, cfg)[0]
