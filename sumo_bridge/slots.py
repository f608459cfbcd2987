"""Worker process slots: spawn, the two pipes, stop; and the replies a pool is waiting for.

A `Slot` is one worker process started with the `spawn` method (it imports libsumo and numpy,
never JAX, and never the driver's __main__ module) and its two OS pipes. `Waiting` holds the
slots with an outstanding message, each with its deadline, in one persistent poller: a dead
worker's pipe reads as EOF (a "crash" marker), one silent past its deadline gets a "hang" marker.
What a pool does about either (replace the worker, replay the run) is the pool's business.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import select
import shutil
import sys
import time
from multiprocessing.connection import Connection
from typing import Any

from sumo_bridge import wire
from sumo_bridge.types import Reply

_CTX = mp.get_context("spawn")
# A worker that has sent its record polls this long for the next phase before it sleeps: waking a
# sleeping process is slow in a VM, a large part of a tick's overhead (README: the benchmarks).
SPIN_S = 2e-4


def _worker_entry(down: Connection, up: Connection, spin_s: float) -> None:
    """Spawned worker's entry: libsumo is imported here, in the worker, never in the driver."""
    from sumo_bridge.worker import worker_main

    worker_main(down, up, spin_s)


@contextlib.contextmanager
def _without_main_module():
    """Keep spawn from re-importing the driver's __main__ in the worker (it may import JAX).

    multiprocessing's spawn re-runs the parent's main module (as __mp_main__) in each child when
    it has a __spec__ or __file__; the worker needs nothing from it, so both are hidden while the
    child's start-up data is computed.
    """
    main = sys.modules.get("__main__")
    saved = {k: main.__dict__[k] for k in ("__spec__", "__file__") if main and k in main.__dict__}
    try:
        if main is not None:
            main.__dict__.pop("__file__", None)
            main.__spec__ = None
        yield
    finally:
        if main is not None:
            main.__dict__.update(saved)


class Slot:
    """One worker process and its two pipes (OS pipes: a round trip costs less than over a
    socket pair, several times less while the cores are busy)."""

    def __init__(self, spin_s: float) -> None:
        down_r, down_w = _CTX.Pipe(duplex=False)  # parent -> worker
        up_r, up_w = _CTX.Pipe(duplex=False)  # worker -> parent
        self.proc = _CTX.Process(target=_worker_entry, args=(down_r, up_w, spin_s), daemon=True)
        with _without_main_module():
            self.proc.start()
        down_r.close()
        up_w.close()  # the worker holds the only write end: its death reads as EOF here
        self.conn: Connection = up_r  # replies are read (and waited on) here
        self._down: Connection = down_w
        self.fd, self.wfd = up_r.fileno(), down_w.fileno()
        self._poller = select.poll()  # persistent: cheaper per tick than Connection.poll
        self._poller.register(self.fd, select.POLLIN)

    def send(self, msg: tuple) -> None:
        if msg[0] == "tick":
            wire.send_tick(self.wfd, msg[1])
        else:
            wire.send_obj(self.wfd, msg)

    def replied(self) -> Reply:
        """The reply to the outstanding message, or a crash marker if the worker died."""
        try:
            return self.recv()
        except (EOFError, OSError):
            self.proc.join(1.0)
            return ("crash", self.proc.exitcode)

    def poll(self, timeout_s: float) -> bool:
        """True once a message (or EOF: the worker died) can be read, False after timeout."""
        return bool(self._poller.poll(max(0, int(timeout_s * 1000 + 0.999))))

    def recv(self) -> Any:
        """The next message; ("rec", packed bytes) for a tick record (see sumo_bridge.wire)."""
        return wire.decode(*wire.recv_frame(self.fd))

    def stop(self, grace_s: float = 2.0) -> None:
        if self.proc.is_alive():
            try:
                self.send(("close",))
            except (OSError, ValueError):
                pass
            self.proc.join(grace_s)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(1.0)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(1.0)
        self._close_pipes()

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(2.0)
        self._close_pipes()

    def _close_pipes(self) -> None:
        wire.forget(self.fd)
        self.conn.close()
        self._down.close()


def stop_all(slots: list[Slot | None], out_root: str) -> None:
    """Stop every slot's worker (graceful close, then terminate/kill) and remove `out_root`."""
    for i, slot in enumerate(slots):
        if slot is not None:
            slot.stop()
            slots[i] = None
    shutil.rmtree(out_root, ignore_errors=True)


class Waiting:
    """The slots with an outstanding message, by key (a pool's row), each with its deadline.

    Kept up to date per message instead of rescanned per tick, all registered in one persistent
    poller.
    """

    def __init__(self) -> None:
        self._by_fd: dict[int, tuple[int, Slot, float, float]] = {}  # (key, slot, due, wait_s)
        self._poller = select.poll()

    def __len__(self) -> int:
        return len(self._by_fd)

    def send(self, key: int, slot: Slot, msg: tuple, wait_s: float) -> None:
        """Send `msg` to `slot`, whose reply is due within `wait_s` (from now)."""
        fd = slot.fd
        if fd not in self._by_fd:
            self._poller.register(fd, select.POLLIN)
        self._by_fd[fd] = (key, slot, time.monotonic() + wait_s, wait_s)
        try:
            slot.send(msg)
        except (OSError, ValueError):
            pass  # a dead worker is detected (and handled) while collecting

    def forget(self, slot: Slot) -> None:
        """Stop waiting for `slot` (its reply was read, or it is being replaced)."""
        if self._by_fd.pop(slot.fd, None) is not None:
            self._poller.unregister(slot.fd)

    def gather(self, need: int) -> list[tuple[int, Reply]]:
        """(key, reply) of at least `need` outstanding slots, plus any others that came with
        them, in key order; a crash marker for a dead worker, a hang marker ("hang", wait_s)
        for one silent past its deadline."""
        out: list[tuple[int, Reply]] = []
        by_fd, poller = self._by_fd, self._poller
        while by_fd and len(out) < need:
            due = min([entry[2] for entry in by_fd.values()])
            events = poller.poll(max(0, int((due - time.monotonic()) * 1000 + 0.999)))
            if not events:
                now = time.monotonic()
                for key, slot, deadline, wait_s in list(by_fd.values()):
                    if deadline <= now:
                        self.forget(slot)
                        out.append((key, ("hang", wait_s)))
                continue
            for fd, _ in events:
                key, slot = by_fd[fd][:2]
                self.forget(slot)
                out.append((key, slot.replied()))
        if len(out) > 1:
            out.sort(key=lambda reply: reply[0])
        return out

    def reply_of(self, slot: Slot) -> Reply:
        """`slot`'s reply alone (the others' wait in their pipes), or a hang marker at its
        deadline."""
        _, _, deadline, wait_s = self._by_fd[slot.fd]
        while not slot.poll(deadline - time.monotonic()):
            if time.monotonic() >= deadline:
                self.forget(slot)
                return ("hang", wait_s)
        self.forget(slot)
        return slot.replied()
