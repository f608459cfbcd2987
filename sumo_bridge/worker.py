"""The worker process: serves one simulation (sumo_bridge.simulation) at a time over two pipes.

Requests come as frames (sumo_bridge.wire) on one pipe, replies go on the other. After sending
a record the worker polls for `spin_s` before it sleeps on its pipe (see sumo_bridge.slots).

Each run is served by a child forked for it, which inherits the pipes and exits when the run
ends; the worker itself never runs SUMO. libsumo is not deterministic across runs in one
process (on cologne1 the same seed's third run in a process differs from its first), but a
child forked from a worker that never ran SUMO starts every run from the same state, so a run
(and its replay on a fresh worker) depends on its seed only. A child that dies takes its worker
with it (same exit code), so a crash reads as before: EOF on the reply pipe.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import select
import signal
import sys
import time
import traceback
from collections.abc import Callable
from multiprocessing.connection import Connection

from sumo_bridge import wire
from sumo_bridge.simulation import Simulation
from sumo_bridge.types import LEAVE_LIGHT


def _die_with_parent() -> None:
    """Linux: SIGKILL this worker when its parent dies, so no orphan outlives a killed driver."""
    with contextlib.suppress(Exception):
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        if os.getppid() == 1:
            os._exit(1)


def _spin_until_readable(poller: select.poll, spin_s: float) -> None:
    """Poll without sleeping for up to `spin_s` (yielding the CPU to anything runnable): a reply
    that comes within it is read without the cost of waking a sleeping process (large in VMs)."""
    end = time.perf_counter() + spin_s
    while not poller.poll(0) and time.perf_counter() < end:
        os.sched_yield()


def worker_main(down: Connection, up: Connection, spin_s: float = 0.0) -> None:
    """Serve one run at a time (a junction's or a network's: sumo_bridge.simulation):
    ("start", RunConfig) | ("tick", codes) | ("replay", cfg, codes)
    | ("bare", cfg, relay) | ("probe",) | ("close",). Replies: ("rec", packed record) | ("done",
    RunSummary) | ("recs", ([packed records], summary)) | ("error", traceback text) | ...
    Frames per sumo_bridge.wire: requests come on `down`, replies go on `up`. Ctrl-C is the
    parent's to handle; the worker ignores SIGINT.
    `spin_s`: how long to poll for the next message before sleeping (sumo_bridge.slots)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    try:
        _serve(down, up, spin_s)
    except _Stop:
        pass


def _serve(down: Connection, up: Connection, spin_s: float) -> None:
    fd, out = down.fileno(), up.fileno()
    poller = select.poll()
    poller.register(fd, select.POLLIN)
    sim: Simulation | None = None
    child = False  # this process is a run's forked child
    while True:
        if spin_s > 0 and sim is not None:
            _spin_until_readable(poller, spin_s)
        try:
            msg = wire.decode(*wire.recv_frame(fd))
        except (EOFError, OSError):
            break
        op = msg[0]
        if op == "close":
            break
        if op in _RUNS and not child:
            if not _forked():
                continue  # the child served the whole run
            child = True
        try:
            if op == "start":
                sim = Simulation(msg[1])
                reply = _step_reply(sim, sim.start())
            elif op == "tick":
                if sim is None:
                    raise RuntimeError("tick before start")
                reply = _step_reply(sim, sim.tick(msg[1]))
            elif op == "replay":
                sim = Simulation(msg[1])
                recs = [sim.start()]
                for phase in msg[2]:
                    if recs[-1] is None:
                        break
                    recs.append(sim.tick(phase))
                summary = None
                if recs[-1] is None:
                    summary, sim = sim.close(), None
                reply = ("recs", (recs, summary))
            elif op == "probe":
                reply = ("probe", {"pid": os.getpid(), "modules": sorted(sys.modules)})
            elif op == "bare":
                sim = Simulation(msg[1])
                sim.start(advance=False)
                steps = sim.run_to_end(_beat(fd, out, poller, spin_s) if msg[2] else None)
                sim.cleanup()
                reply = ("bare", (steps, sim.time))
            else:
                raise ValueError(f"unknown message {op!r}")
        except Exception:
            cfg = sim.cfg if sim is not None else None
            where = f"{cfg.scenario} seed {cfg.seed}: " if cfg is not None else ""
            reply = ("error", where + traceback.format_exc())
            if sim is not None:
                sim.cleanup()
                sim = None
        try:
            if reply[0] == "rec":
                wire.send_record(out, reply[1])
            else:
                wire.send_obj(out, reply)
        except (BrokenPipeError, OSError):
            break
        if reply[0] == "done":
            sim = None
        if child and _run_over(reply):
            os._exit(0)
    if sim is not None:
        sim.cleanup()
    if child:
        os._exit(_CLOSED)  # the pool closed (or died) mid-run: the worker stops too


_RUNS = ("start", "replay", "bare")  # the messages that begin a run (in a forked child)
_CLOSED = 75  # a child's exit code: its worker should stop as well


class _Stop(Exception):
    pass


def _forked() -> bool:
    """Fork a child for the next run: True in the child. The worker waits for it; a child that
    read "close" stops the worker, one that died kills it with the child's exit code."""
    pid = os.fork()
    if pid == 0:
        _die_with_parent()  # PR_SET_PDEATHSIG is not inherited through fork
        return True
    _, status = os.waitpid(pid, 0)
    code = os.waitstatus_to_exitcode(status)
    if code == _CLOSED:
        raise _Stop
    if code != 0:
        os._exit(code if code > 0 else 128 - code)  # killed by signal N: 128 + N, as a shell
    return False


def _run_over(reply: tuple) -> bool:
    """A run's child has sent its last reply (the run ended, failed or was replayed to its end)."""
    kind = reply[0]
    return kind in ("done", "error", "bare") or (kind == "recs" and reply[1][1] is not None)


def _beat(fd: int, out: int, poller: select.poll, spin_s: float) -> Callable[[], None]:
    """The relay floor's per-tick round trip: a tick frame up, wait (as for a phase) for one
    back; no measurement, nothing set."""

    def beat() -> None:
        wire.send_tick(out, LEAVE_LIGHT)
        if spin_s > 0:
            _spin_until_readable(poller, spin_s)
        kind, _ = wire.recv_frame(fd)
        if kind != wire.TICK:
            raise RuntimeError(f"relay: expected a tick frame, got kind {kind}")

    return beat


def _step_reply(sim: Simulation, rec: bytes | None) -> tuple:
    if rec is not None:
        return ("rec", rec)
    return ("done", sim.close())
