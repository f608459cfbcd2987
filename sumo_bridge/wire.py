"""The pipe protocol between the pool and its workers: small typed binary frames.

A frame is a 5-byte header (kind, payload length) and a payload. The two messages of every
decision tick have fixed binary layouts (an int32 code per light, or -1 for every light; a
packed record: sumo_bridge.types.record_dtype), everything else
(start, replay, summaries, errors) is pickled. One syscall per frame on the hot path keeps the
lockstep round trip short. Reads loop until the frame is complete; EOF (the peer died) raises
EOFError. Raw file descriptors rather than multiprocessing's Connection: Connection.recv pickles
every message and reads its length and its body in two syscalls, and the ticks were measured
faster so.
"""

from __future__ import annotations

import os
import pickle
import struct
from typing import Any

import numpy as np

HEADER = struct.Struct("<BI")
PICKLED, TICK, RECORD, ACTIONS = 1, 2, 3, 4
_PHASE = struct.Struct("<i")
_CHUNK = 1 << 16  # first read of a frame
_left: dict[int, bytes] = {}  # fd -> bytes read beyond the last frame
_TICK_FRAMES: dict[int, bytes] = {}  # phase code -> its whole frame
# A tick whose every code is END_RUN ends the run there (truncated), without stepping: an
# environment's reset before its episode's end (sumo_bridge.env).
END_RUN = -2


def ends_run(codes: int | bytes) -> bool:
    """Whether a tick's codes (one int, or int32 bytes per light) are all END_RUN."""
    if isinstance(codes, bytes):
        return len(codes) > 0 and bool((np.frombuffer(codes, "<i4") == END_RUN).all())
    return codes == END_RUN


def unpack_records(records: list[bytes], dtype: np.dtype) -> np.ndarray:
    """Packed records (sumo_bridge.types.record_dtype) as one (T,) array."""
    return np.frombuffer(b"".join(records), dtype=dtype)


def _write(fd: int, data: bytes) -> None:
    n = os.write(fd, data)  # a small frame goes whole (pipe writes up to PIPE_BUF are atomic)
    if n < len(data):  # only a large one needs a view over what is left
        view = memoryview(data)[n:]
        while view:
            n = os.write(fd, view)
            view = view[n:]


def _read(fd: int, n: int) -> bytes:
    chunks, left = [], n
    while left:
        chunk = os.read(fd, left)
        if not chunk:
            raise EOFError("peer closed the pipe")
        chunks.append(chunk)
        left -= len(chunk)
    return chunks[0] if len(chunks) == 1 else b"".join(chunks)


def _frame(kind: int, payload: bytes) -> bytes:
    return HEADER.pack(kind, len(payload)) + payload


def send_frame(fd: int, kind: int, payload: bytes) -> None:
    _write(fd, _frame(kind, payload))


def recv_frame(fd: int) -> tuple[int, bytes]:
    """One frame; a small frame (every per-tick message) takes a single read. Bytes read past
    the frame (a peer that sent two frames, e.g. a tick then "close") wait for the next call."""
    data = _left.pop(fd, b"")
    if len(data) < HEADER.size:
        chunk = os.read(fd, _CHUNK)
        if not chunk:
            raise EOFError("peer closed the pipe")
        data += chunk
        if len(data) < HEADER.size:
            data += _read(fd, HEADER.size - len(data))
    kind, n = HEADER.unpack_from(data)
    end = HEADER.size + n
    if len(data) < end:
        data += _read(fd, end - len(data))
    elif len(data) > end:
        _left[fd] = data[end:]
    return kind, data[HEADER.size : end]


def forget(fd: int) -> None:
    """Drop any bytes buffered for `fd` (its pipe is closed; the number may be reused)."""
    _left.pop(fd, None)


def send_obj(fd: int, obj: Any) -> None:
    send_frame(fd, PICKLED, pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


def send_tick(fd: int, phase: int | bytes) -> None:
    """A tick: one code per light (int32 each, as bytes), or -1 for every light (the floors)."""
    if isinstance(phase, bytes):
        _write(fd, _frame(ACTIONS, phase))
        return
    frame = _TICK_FRAMES.get(phase)
    if frame is None:
        frame = _TICK_FRAMES[phase] = _frame(TICK, _PHASE.pack(phase))
    _write(fd, frame)


def send_record(fd: int, rec: bytes) -> None:
    send_frame(fd, RECORD, rec)


def decode(kind: int, payload: bytes) -> tuple:
    """A frame as a message tuple: ("tick", phase or greens bytes), ("rec", packed record) or the
    pickled tuple."""
    if kind == TICK:
        return ("tick", _PHASE.unpack(payload)[0])
    if kind == ACTIONS:
        return ("tick", bytes(payload))
    if kind == RECORD:
        return ("rec", payload)
    if kind == PICKLED:
        return pickle.loads(payload)
    raise ValueError(f"unknown frame kind {kind}")
