"""Each batch row's decision records, kept in per-key buffers until its run ends; what the
wirings share in making them (which lights a decision sets, the trace's columns)."""

from __future__ import annotations

from typing import Any

import numpy as np


def light_mask(policy: str, action: np.ndarray, valid: np.ndarray, logged: np.ndarray):
    """Which lights a decision sets, shaped like `action` ((G,) or (G, L)): every fresh row's
    ("every_tick"), none ("program": the net's own programs run), or those whose action changed
    ("on_switch")."""
    rows = valid.reshape(valid.shape + (1,) * (action.ndim - 1))
    if policy == "program":
        return np.zeros_like(action, bool)
    if policy == "every_tick":
        return np.broadcast_to(rows, action.shape)
    return rows & (action != logged)


def with_trace(record: dict[str, np.ndarray], trace: Any) -> dict[str, np.ndarray]:
    """`record` with the controller's trace fields as `trace_<field>`."""
    record.update({f"trace_{k}": v for k, v in trace._asdict().items()})
    return record


def columns(name: str, arr: np.ndarray) -> dict[str, np.ndarray]:
    """(T, ...) -> columns over T: `name` for scalars, `name_<i>[_<j>...]` per element else."""
    if arr.ndim == 1:
        return {name: arr}
    flat = arr.reshape(arr.shape[0], -1)
    return {
        f"{name}_" + "_".join(map(str, idx)): flat[:, j]
        for j, idx in enumerate(np.ndindex(*arr.shape[1:]))
    }


class TickLog:
    """Per-key buffers (W, capacity, ...): a decision writes its fresh rows with one assignment per
    key, a finished run's ticks are a slice."""

    def __init__(self, rows: int, capacity: int = 512):
        self.rows, self.capacity = rows, capacity
        self.n = np.zeros(rows, np.int64)  # ticks logged per row
        self.buffers: dict[str, np.ndarray] = {}

    def append(self, record: dict[str, np.ndarray], fresh: np.ndarray) -> None:
        """Log `record` (each value (G, ...), its first len(fresh) entries the rows `fresh`)."""
        at = self.n[fresh]
        if at.size and at.max() >= self.capacity:
            self.capacity *= 2
            self.buffers = {k: _grown(b, self.capacity) for k, b in self.buffers.items()}
        for key, value in record.items():
            buf = self.buffers.get(key)
            if buf is None:
                value = np.asarray(value)
                buf = np.zeros((self.rows, self.capacity, *value.shape[1:]), value.dtype)
                self.buffers[key] = buf
            buf[fresh, at] = value[: fresh.size]
        self.n[fresh] += 1

    def take(self, row: int) -> dict[str, np.ndarray]:
        """The row's ticks (T, ...) per key; the row starts empty again."""
        n, self.n[row] = int(self.n[row]), 0
        return {k: b[row, :n].copy() for k, b in self.buffers.items()}


def _grown(buf: np.ndarray, capacity: int) -> np.ndarray:
    out = np.zeros((buf.shape[0], capacity, *buf.shape[2:]), buf.dtype)
    out[:, : buf.shape[1]] = buf
    return out
