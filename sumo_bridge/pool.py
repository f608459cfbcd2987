"""A supervised pool of libsumo worker processes, stepped in lockstep or streamed.

Each worker is a process started with the `spawn` method; it imports libsumo and numpy, never JAX,
and hosts one simulation at a time. `tick(phases) -> TickBatch` has fixed shapes (B,) and (B, D),
where B is the batch size given to `start` (at most the number of workers; rows beyond the seeds
are padding, done from the start). Rows whose runs ended are masked (`done`), never dropped, so the
controller sees the same shapes from the first tick to the last. In lockstep (`min_ready=None`)
every running row answers each call; streaming (`min_ready=k`) returns as soon as k rows have, and
the others are still stepping (neither valid nor done). `launch(row, seed)` starts a new run in a
row whose run has ended; its first tick arrives with a later call. `run_batch` runs any number of
seeds that way.

Supervision: a worker that crashes, hangs past `timeout_s` (counted from the message it has not
answered) or raises produces a `BridgeError` naming the scenario and seed; the pool kills it,
starts a fresh worker and replays that run from its start with the same seed and the phases sent
so far (SUMO is deterministic, and the replayed records are checked against the ones already
delivered), then carries on. If the retry fails too, the run is recorded as a `RunFailure` and its
row is done. Errors are kept in `pool.errors` and logged; `result(row)` / `summaries()` give each
run's outcome. `close()` (also on Ctrl-C through the context manager, and at interpreter exit)
shuts every worker down and removes `out_root`, the pool's folder for the runs' SUMO outputs (a
killed worker cannot remove its own); workers also die with their parent (Linux
PR_SET_PDEATHSIG, which follows the *thread* that started them: create and tick the pool from a
thread that outlives it, e.g. the main thread). Workers do not re-import the driver's __main__
module, so a driver that imports JAX never gets JAX into its workers. Workers are not bound to a
scenario: `set_scenario` switches the pool between runs.

Messages are small binary frames (sumo_bridge.wire) over two OS pipes per worker: per tick a phase
code down and a fixed-layout record up, each one read syscall. Measurement per tick (SPEC 4) uses
12 per-edge aggregates plus type look-ups cached per vehicle ("edge", the default) or 4 edge
queries, one vehicle list and two calls per vehicle on the incoming edges ("ordered", the
published summation order). With no more workers than cores, a worker polls for `spin_s` before it
sleeps on its pipe (SPIN_S).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import select
import shutil
import sys
import tempfile
import time
import weakref
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from sumo_bridge import wire
from sumo_bridge.generate import SumoFiles, build_scenario, check_network, sumo_version
from sumo_bridge.scenario import Scenario
from sumo_bridge.types import (
    LEAVE_LIGHT,
    BridgeError,
    RunConfig,
    RunFailure,
    RunSummary,
    TickBatch,
    empty_batch,
    write_record,
)

log = logging.getLogger("sumo_bridge")
_CTX = mp.get_context("spawn")
# A worker that has sent its record polls this long for the next phase before it sleeps: waking a
# sleeping process costs tens of microseconds here (a VM), a large part of a tick's overhead.
SPIN_S = 2e-4


def action_phases(scenario: Scenario, actions: np.ndarray, set_mask: np.ndarray | None = None):
    """Map actions (0 = NS green, 1 = EW green) to SUMO phase indices; -1 where not `set_mask`."""
    actions = np.asarray(actions)
    integer = np.issubdtype(actions.dtype, np.integer) or actions.dtype == bool
    if (
        actions.ndim != 1
        or not integer
        or (actions.size and (actions.min() < 0 or actions.max() > 1))
    ):
        raise ValueError(f"actions: expected a (B,) array of 0/1, got {actions!r}")
    table = np.asarray(scenario.signal.action_phases, dtype=np.int32)
    phases = table[actions.astype(np.int64)]
    if set_mask is not None:
        phases = np.where(np.asarray(set_mask, dtype=bool), phases, np.int32(LEAVE_LIGHT))
    return phases.astype(np.int32)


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


class _Slot:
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

    def replied(self) -> tuple[str, Any]:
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


@dataclass
class _Row:
    cfg: RunConfig
    faults: tuple[str, int, int] | None  # (kind, at_tick, attempts it applies to)
    attempt: int = 1
    records: list | None = None
    phases: list | None = None
    done: bool = False
    result: RunSummary | RunFailure | None = None
    first_error: str = ""
    deadline: float = 0.0  # monotonic time by which the outstanding reply is due
    wait_s: float = 0.0  # the timeout that deadline came from (for the error message)

    def config(self) -> RunConfig:
        if self.faults is not None and self.attempt <= self.faults[2]:
            return replace(self.cfg, fault=(self.faults[0], self.faults[1]))
        return replace(self.cfg, fault=None)


class SumoPool:
    """Supervised libsumo workers for one scenario, stepped in lockstep (see the module doc)."""

    def __init__(
        self,
        scenario: Scenario,
        workers: int = 2,
        timeout_s: float = 60.0,
        *,
        max_ticks: int | None = None,
        max_time: float | None = None,
        measure_mode: str = "edge",
        trip_outputs: bool = True,
        cache_dir: str | None = None,
        spin_s: float | None = None,
    ):
        if workers < 1:
            raise ValueError(f"workers: expected >= 1, got {workers}")
        if timeout_s <= 0:
            raise ValueError(f"timeout_s: expected > 0, got {timeout_s}")
        if measure_mode not in ("ordered", "edge"):
            raise ValueError(f"measure_mode: expected 'ordered' or 'edge', got {measure_mode!r}")
        self._cache_dir = cache_dir
        self._rows: list[_Row | None] = []  # one per batch row; None: padding, never used
        self.set_scenario(scenario)
        self.timeout_s = float(timeout_s)
        self.max_ticks = max_ticks
        self.max_time = max_time
        self.measure_mode = measure_mode
        self.trip_outputs = trip_outputs
        if spin_s is None:  # spinning only pays while no worker waits for a core
            spin_s = SPIN_S if workers <= (os.cpu_count() or 1) else 0.0
        if spin_s < 0:
            raise ValueError(f"spin_s: expected >= 0, got {spin_s}")
        self.spin_s = float(spin_s)
        self.relayed = 0  # round trips of the last bare_runs(relay=True) or echo_runs
        self.sumo_version = sumo_version()
        self.errors: list[BridgeError] = []
        self._slots: list[_Slot | None] = [None] * workers
        self._batch: TickBatch | None = None
        # Per-tick bookkeeping, kept up to date instead of rescanned: the rows whose fresh record
        # waits for a phase, and the workers with an outstanding message (fd -> row), all
        # registered in one persistent poller.
        self._ready: list[int] = []
        self._pending: dict[int, int] = {}
        self._poller = select.poll()
        self._closed = False
        # the runs' SUMO output folders go here; a killed worker cannot remove its own
        self.out_root = tempfile.mkdtemp(prefix="sumo_bridge_pool_")
        self._finalizer = weakref.finalize(self, _stop_all, self._slots, self.out_root)
        for i in range(workers):
            self._slots[i] = _Slot(self.spin_s)

    # -- context management ----------------------------------------------------------------

    def __enter__(self) -> SumoPool:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Shut every worker down (graceful close, then terminate/kill) and remove the runs'
        output folders; idempotent."""
        self._closed = True
        _stop_all(self._slots, self.out_root)

    def set_scenario(self, scenario: Scenario) -> None:
        """Run `scenario` from the next start/launch on (the workers are not scenario-bound; no
        run may be live)."""
        if self._rows and not self.all_done:
            raise RuntimeError("set_scenario() while runs are still live")
        self.files: SumoFiles = build_scenario(scenario, self._cache_dir)
        self.num_phases = check_network(scenario, self.files.net_file)
        self.scenario = scenario

    @property
    def workers(self) -> int:
        return len(self._slots)

    def probe_workers(self) -> list[dict[str, Any]]:
        """Diagnostics from each idle worker: its pid and the modules it has imported."""
        out = []
        for slot in self._slots:
            assert slot is not None
            slot.send(("probe",))
            if not slot.poll(self.timeout_s):
                raise BridgeError(f"worker {slot.proc.pid} did not answer a probe")
            kind, payload = slot.recv()
            if kind != "probe":
                raise BridgeError(f"worker {slot.proc.pid}: unexpected reply {kind!r} to a probe")
            out.append(payload)
        return out

    def worker_pids(self) -> list[int | None]:
        return [s.proc.pid if s is not None else None for s in self._slots]

    # -- runs --------------------------------------------------------------------------------

    def run_config(self, seed: int, **overrides: Any) -> RunConfig:
        sc, files = self.scenario, self.files
        cfg = RunConfig(
            scenario=sc.label,
            seed=int(seed),
            net_file=files.net_file,
            route_files=files.route_files,
            directions=sc.directions,
            tls_id=sc.signal.tls_id,
            sumo_version=self.sumo_version,
            initial_phase=sc.signal.start_phase,
            begin=sc.simulation.begin,
            end=sc.simulation.end,
            time_to_teleport=sc.simulation.time_to_teleport,
            decision_interval=sc.simulation.decision_interval,
            sumo_options=sc.simulation.sumo_options,
            disturbances=sc.disturbances,
            max_ticks=self.max_ticks,
            max_time=self.max_time,
            measure_mode=self.measure_mode,
            trip_outputs=self.trip_outputs,
            out_root=self.out_root,
        )
        return replace(cfg, **overrides)

    def start(
        self,
        seeds: Sequence[int],
        *,
        batch_size: int | None = None,
        initial_phase: int | str | None = "scenario",
        initial_duration: float | None = None,
        faults: dict[int, tuple[str, int, int]] | None = None,
    ) -> TickBatch:
        """Start one run per seed (row i = seeds[i]) and return the first tick (t = interval).

        The initial light is set before the first step: `initial_phase` (default: the scenario's,
        EW green; None leaves the program alone) and optionally `initial_duration` (s). Rows from
        len(seeds) to batch_size are padding, done from the start. `faults` is a test hook:
        row -> (kind "raise" | "hang" | "exit", at_tick, number of attempts it hits).
        """
        if self._closed:
            raise RuntimeError("SumoPool is closed")
        if not self.all_done and self._rows:
            raise RuntimeError("start() while runs are still live; tick them to the end first")
        b = len(seeds) if batch_size is None else batch_size
        if len(seeds) > self.workers or b > self.workers or b < len(seeds):
            raise ValueError(
                f"seeds: {len(seeds)} seeds in a batch of {b} rows need batch <= workers "
                f"({self.workers}); use run_batch() to run more seeds in chunks"
            )
        if len(set(int(s) for s in seeds)) != len(seeds):
            raise ValueError(f"seeds: duplicates in {list(seeds)}")
        overrides: dict[str, Any] = {"initial_duration": initial_duration}
        if initial_phase != "scenario":
            overrides["initial_phase"] = initial_phase
        faults = faults or {}
        self._rows = [None] * b
        self._ready = []
        batch = empty_batch(b)
        batch.done[:] = True
        self._batch = batch
        for i, seed in enumerate(seeds):
            self._launch(i, self.run_config(seed, **overrides), faults.get(i))
        return self._collect(len(seeds))

    def launch(
        self,
        row: int,
        seed: int,
        *,
        initial_phase: int | str | None = "scenario",
        initial_duration: float | None = None,
    ) -> None:
        """Start a new run of `seed` in batch row `row`, whose last run has ended (streaming).

        Returns at once; the run's first tick arrives in a later `tick()` batch (valid, tick 1).
        Until then the row is in flight: neither valid nor done. Read the previous run's
        `result(row)` and `ticks(row)` before launching: they go with it.
        """
        if self._batch is None:
            raise RuntimeError("launch() before start(): start() sets the batch size")
        b = self._batch.done.shape[0]
        if not 0 <= row < b:
            raise ValueError(f"row: expected 0 <= row < {b}, got {row}")
        old = self._rows[row]
        if old is not None and not old.done:
            raise RuntimeError(f"launch(): row {row} (seed {old.cfg.seed}) is still running")
        live = {r.cfg.seed for r in self._rows if r is not None and not r.done}
        if int(seed) in live:
            raise ValueError(f"seed: {seed} is already running in another row")
        overrides: dict[str, Any] = {"initial_duration": initial_duration}
        if initial_phase != "scenario":
            overrides["initial_phase"] = initial_phase
        self._launch(row, self.run_config(seed, **overrides), None)

    def result(self, row: int) -> RunSummary | RunFailure:
        """The summary (or failure) of the run that last ended in batch row `row`."""
        r = self._rows[row] if self._rows and 0 <= row < len(self._rows) else None
        if r is None or not r.done or r.result is None:
            raise RuntimeError(f"result(): row {row} has no finished run")
        return r.result

    def ticks(self, row: int) -> dict[str, np.ndarray]:
        """The ticks delivered by the run in batch row `row` (so far, if it is running), decoded
        in one call: TickBatch fields with a leading T (`valid` all true, `done` all false) and
        "phase_set" (T,), the code sent after each tick (-1 also where none was sent yet)."""
        r = self._rows[row] if self._rows and 0 <= row < len(self._rows) else None
        if r is None or self._batch is None:
            raise RuntimeError(f"ticks(): row {row} holds no run")
        rec = wire.unpack_records(r.records)
        n = rec.shape[0]
        out = {f: np.asarray(rec[f], dtype=getattr(self._batch, f).dtype) for f in rec.dtype.names}
        out["valid"], out["done"] = np.ones(n, bool), np.zeros(n, bool)
        sent = np.full(n, LEAVE_LIGHT, np.int32)
        sent[: min(n, len(r.phases))] = r.phases[:n]
        return {**{f: out[f] for f in TickBatch._fields}, "phase_set": sent}

    def _launch(self, i: int, cfg: RunConfig, faults: tuple[str, int, int] | None) -> None:
        assert self._batch is not None
        self._rows[i] = _Row(cfg, faults, records=[], phases=[])
        self._batch.done[i] = False
        self._send(i, ("start", self._rows[i].config()))

    def tick(self, phases: np.ndarray | Sequence[int], min_ready: int | None = None) -> TickBatch:
        """Set the phase of each row that was valid in the last batch (-1 = leave the light
        alone) and step it to its next decision; the other rows' entries are ignored.

        Lockstep (`min_ready=None`): wait for every running row. Streaming (`min_ready=k`):
        return once k rows have answered (fewer if fewer are running), with every other answer
        that has already arrived; the rows still stepping are neither valid nor done.
        """
        if self._batch is None:
            raise RuntimeError("tick() before start()")
        if min_ready is not None and min_ready < 1:
            raise ValueError(f"min_ready: expected None or >= 1, got {min_ready}")
        phases = np.asarray(phases)
        b = self._batch.done.shape[0]
        if phases.shape != (b,) or phases.dtype.kind not in "iu":
            raise ValueError(f"phases: expected ({b},) integers, got {phases.dtype} {phases.shape}")
        codes = phases.tolist()
        ready, top = self._ready, self.num_phases
        for i in ready:  # validate every row before any worker moves
            if not LEAVE_LIGHT <= codes[i] < top:
                raise ValueError(
                    f"phases[{i}]: expected -1 or a phase index below {top}, got {codes[i]}"
                )
        self._ready = []
        for i in ready:
            self._rows[i].phases.append(codes[i])  # type: ignore[union-attr]
            self._send(i, ("tick", codes[i]))
        running = len(self._pending)  # every running row now has an outstanding message
        return self._collect(running if min_ready is None else min(min_ready, running))

    def bare_runs(
        self, seeds: Sequence[int], trip_outputs: bool | None = None, relay: bool = False
    ) -> list[tuple[int, float]]:
        """Baseline: each seed stepped to the end with the static program and no measurement,
        handed to whichever worker is free; returns (steps, end time) per seed. Unsupervised.
        `trip_outputs` (default: the pool's) keeps SUMO's tripinfo/emission/statistics outputs.
        `relay` (the relay floor): at each decision tick the worker sends a tick frame and waits
        for the one this loop sends straight back, the bridge's round trip with nothing else;
        `relayed` then counts those round trips."""
        outputs = self.trip_outputs if trip_outputs is None else trip_outputs

        def message(seed: int) -> tuple:
            cfg = self.run_config(seed, measure=False, initial_phase=None, trip_outputs=outputs)
            return ("bare", cfg, relay)

        return self._free_runs("bare", seeds, message, wire.TICK, "bare")

    def echo_runs(self, seeds: Sequence[int]) -> list[RunSummary]:
        """The echo floor: each seed run on the bridge's own worker path (start, the full
        per-tick measurement and record, the trip-level summary) with SUMO's program left
        running, but this loop answers each record with -1 at once, unread: no batch, no policy,
        no supervision. Returns each run's summary; `relayed` counts the records answered."""

        def message(seed: int) -> tuple:
            return ("start", self.run_config(seed, initial_phase=None))

        return self._free_runs("echo", seeds, message, wire.RECORD, "done")

    def _free_runs(
        self,
        what: str,
        seeds: Sequence[int],
        message: Callable[[int], tuple],
        answer: int,
        last: str,
    ) -> list:
        """Each seed's run (`message(seed)` starts it) handed to whichever worker is free; every
        frame of kind `answer` is answered at once with a LEAVE_LIGHT tick (counted in
        `relayed`) until the run's `last` reply, whose payload is the seed's result."""
        if self._rows and not self.all_done:
            raise RuntimeError(f"{what} runs while runs are still live")
        todo = list(enumerate(seeds))
        out: dict[int, Any] = {}
        busy: dict[int, tuple[_Slot, int]] = {}  # fd -> (slot, index of its seed)
        idle = [s for s in self._slots if s is not None]
        poller = select.poll()
        self.relayed = 0
        wait_s = self.timeout_s * 100  # a whole run, not one tick
        while todo or busy:
            while todo and idle:
                slot = idle.pop()
                k, seed = todo.pop(0)
                slot.send(message(seed))
                busy[slot.fd] = (slot, k)
                poller.register(slot.fd, select.POLLIN)
            events = poller.poll(int(wait_s * 1000))
            if not events:
                raise BridgeError(f"{what} runs: no worker answered within {wait_s} s")
            for fd, _ in events:
                slot, k = busy[fd]
                frame = wire.recv_frame(fd)
                if frame[0] == answer:
                    slot.send(("tick", LEAVE_LIGHT))
                    self.relayed += 1
                    continue
                kind, payload = wire.decode(*frame)
                if kind != last:
                    raise BridgeError(f"{what} run of seed {seeds[k]} failed: {payload}")
                poller.unregister(fd)
                del busy[fd]
                out[k] = payload
                idle.append(slot)
        return [out[k] for k in range(len(seeds))]

    @property
    def all_done(self) -> bool:
        return bool(self._rows) and all(r is None or r.done for r in self._rows)

    def summaries(self) -> list[RunSummary | RunFailure]:
        """One entry per row holding a run (the last start's seeds, in row order, when nothing
        was launched since); every run must have ended."""
        if not self.all_done:
            raise RuntimeError("summaries() before every run has ended")
        return [r.result for r in self._rows if r is not None]  # type: ignore[misc]

    # -- internals ---------------------------------------------------------------------------

    def _send(self, i: int, msg: tuple, timeout_s: float | None = None) -> None:
        slot, row = self._slots[i], self._rows[i]
        assert slot is not None and row is not None
        row.wait_s = self.timeout_s if timeout_s is None else timeout_s
        row.deadline = time.monotonic() + row.wait_s
        if slot.fd not in self._pending:
            self._pending[slot.fd] = i
            self._poller.register(slot.fd, select.POLLIN)
        try:
            slot.send(msg)
        except (OSError, ValueError):
            pass  # a dead worker is detected (and handled) while collecting

    def _forget(self, slot: _Slot) -> None:
        """Stop waiting for `slot` (its reply was read, or it is being replaced)."""
        if self._pending.pop(slot.fd, None) is not None:
            self._poller.unregister(slot.fd)

    def _collect(self, need: int) -> TickBatch:
        """Replies of at least `need` outstanding rows, applied; the batch as a copy."""
        batch = self._batch
        assert batch is not None
        batch.valid[:] = False
        replies = self._gather(need)
        for i, (kind, payload) in replies:
            while kind in ("crash", "hang", "error"):
                kind, payload = self._recover(i, kind, payload)
            self._apply(i, kind, payload)
        return TickBatch(*(a.copy() for a in batch))

    def _gather(self, need: int) -> list[tuple[int, tuple[str, Any]]]:
        """(row, reply) of at least `need` outstanding rows, plus any others that came with
        them, in row order.

        A dead worker's pipe reads as EOF (a crash marker); a row silent past its deadline (set
        when its message was sent) gets a hang marker.
        """
        out: list[tuple[int, tuple[str, Any]]] = []
        pending, rows, slots = self._pending, self._rows, self._slots
        while pending and len(out) < need:
            due = min([rows[i].deadline for i in pending.values()])  # type: ignore[union-attr]
            events = self._poller.poll(max(0, int((due - time.monotonic()) * 1000 + 0.999)))
            if not events:
                now = time.monotonic()
                for i in list(pending.values()):
                    row, slot = rows[i], slots[i]
                    assert row is not None and slot is not None
                    if row.deadline <= now:
                        self._forget(slot)
                        out.append((i, ("hang", row.wait_s)))
                continue
            for fd, _ in events:
                i = pending[fd]
                slot = slots[i]
                assert slot is not None
                self._forget(slot)
                out.append((i, slot.replied()))
        if len(out) > 1:
            out.sort(key=lambda reply: reply[0])
        return out

    def _await(self, i: int) -> tuple[str, Any]:
        """Row i's reply alone (the others' wait in their pipes), or a hang marker at its
        deadline."""
        slot, row = self._slots[i], self._rows[i]
        assert slot is not None and row is not None
        while not slot.poll(row.deadline - time.monotonic()):
            if time.monotonic() >= row.deadline:
                self._forget(slot)
                return ("hang", row.wait_s)
        self._forget(slot)
        return slot.replied()

    def _describe(self, i: int, kind: str, payload: Any) -> BridgeError:
        row = self._rows[i]
        assert row is not None
        n = len(row.records)
        if kind == "crash":
            what = f"worker process died (exit code {payload})"
        elif kind == "hang":
            what = f"worker did not answer within {float(payload):.1f} s (hung)"
        else:
            what = f"worker raised:\n{payload}"
        message = (
            f"scenario {row.cfg.scenario!r} seed {row.cfg.seed} (attempt {row.attempt}, after "
            f"{n} ticks): {what}"
        )
        return BridgeError(message, scenario=row.cfg.scenario, seed=row.cfg.seed, detail=kind)

    def _replace_worker(self, i: int) -> None:
        slot = self._slots[i]
        if slot is not None:
            self._forget(slot)  # its fd number is about to be reused
            slot.kill()
        self._slots[i] = _Slot(self.spin_s)

    def _recover(self, i: int, kind: str, payload: Any) -> tuple[str, Any]:
        """Record the error, replace the worker, and replay the run once; else record failure."""
        row = self._rows[i]
        assert row is not None
        err = self._describe(i, kind, payload)
        self.errors.append(err)
        log.error("%s", err)
        self._replace_worker(i)
        if row.attempt >= 2:
            return ("failed", err)
        row.first_error = str(err)
        row.attempt += 1
        n = len(row.phases) + 1
        self._send(i, ("replay", row.config(), list(row.phases)), self.timeout_s * (2 + n / 20))
        reply = self._await(i)
        kind2, payload2 = reply
        if kind2 != "recs":
            return reply
        recs, summary = payload2
        if recs[:-1] != row.records:
            bad = next(k for k, (a, b) in enumerate(zip(recs, row.records, strict=False)) if a != b)
            return (
                "error",
                f"replay diverged from the delivered records at tick {bad + 1} "
                f"(non-deterministic simulation?)",
            )
        last = recs[-1]
        return ("rec", last) if last is not None else ("done", summary)

    def _apply(self, i: int, kind: str, payload: Any) -> None:
        row, batch = self._rows[i], self._batch
        assert row is not None and batch is not None
        if kind == "rec":
            row.records.append(payload)
            write_record(batch, i, wire.unpack_record(payload))
            batch.valid[i] = True
            self._ready.append(i)
        elif kind == "done":
            summary: RunSummary = payload
            if row.attempt > 1:
                summary = replace(summary, retried=True)
            row.result, row.done = summary, True
            batch.done[i] = True
        elif kind == "failed":
            row.result = RunFailure(
                scenario=row.cfg.scenario,
                seed=row.cfg.seed,
                sumo_version=self.sumo_version,
                error=str(payload),
                first_error=row.first_error,
                n_ticks=len(row.records),
            )
            row.done = True
            batch.done[i] = True
        else:
            raise BridgeError(f"unexpected worker reply {kind!r}", scenario=row.cfg.scenario)


def _stop_all(slots: list[_Slot | None], out_root: str) -> None:
    for i, slot in enumerate(slots):
        if slot is not None:
            slot.stop()
            slots[i] = None
    shutil.rmtree(out_root, ignore_errors=True)


# ----------------------------------------------------------------------------------------------
# Convenience: many seeds, any batch size


@dataclass(frozen=True)
class RunResult:
    """One run: its summary (or failure) and its per-tick trace (T rows, only valid ticks)."""

    seed: int
    summary: RunSummary | RunFailure
    trace: dict[str, np.ndarray]  # TickBatch fields with leading T, plus "phase_set" (T,)


Policy = Callable[[TickBatch], np.ndarray]
Ended = tuple[int, int, "RunSummary | RunFailure", "dict[str, np.ndarray] | None"]


class RowFeeder:
    """Which seed each batch row of a streamed pool runs, and the seeds still to start.

    `first` goes to `pool.start(first, batch_size=pool.workers, ...)`; after each batch,
    `turn_over(batch)` collects the runs that ended and launches the next seed in each freed row.
    `with_ticks`: each ended run also brings its delivered ticks (`SumoPool.ticks`).
    """

    def __init__(
        self, pool: SumoPool, seeds: Sequence[int], *, with_ticks: bool = False, **light: Any
    ):
        if len(set(int(s) for s in seeds)) != len(seeds):
            raise ValueError(f"seeds: duplicates in {list(seeds)}")
        self.pool, self.light, self.with_ticks = pool, light, with_ticks
        self.queue = deque(int(s) for s in seeds)
        self.owner: list[int | None] = [
            self.queue.popleft() if self.queue else None for _ in range(pool.workers)
        ]
        self.first = [s for s in self.owner if s is not None]

    @property
    def finished(self) -> bool:
        return all(s is None for s in self.owner)

    def turn_over(self, batch: TickBatch) -> tuple[list[Ended], list[int]]:
        """(row, seed, result, ticks or None) of each run that has ended in `batch`, and the rows
        where the next seed was launched (their new seeds are in `owner`)."""
        ended: list[Ended] = []
        launched: list[int] = []
        done = batch.done.tolist()
        for r, seed in enumerate(self.owner):
            if seed is None or not done[r]:
                continue
            ticks = self.pool.ticks(r) if self.with_ticks else None
            ended.append((r, seed, self.pool.result(r), ticks))
            self.owner[r] = None
            if self.queue:
                self.owner[r] = self.queue.popleft()
                self.pool.launch(r, self.owner[r], **self.light)
                launched.append(r)
        return ended, launched


def run_batch(
    scenario: Scenario,
    seeds: Sequence[int],
    policy: Policy,
    *,
    workers: int = 2,
    timeout_s: float = 60.0,
    pool: SumoPool | None = None,
    min_ready: int | None = None,
    faults: dict[int, tuple[str, int, int]] | None = None,
    **light: Any,
) -> list[RunResult]:
    """Run every seed to the end in `pool.workers` rows; a row whose run ends starts the next seed.

    `policy(batch) -> (W,) phase codes` (SUMO phase index, -1 = leave the light) is called once per
    batch; only the valid rows' entries are used. `min_ready` as in `SumoPool.tick` (None:
    lockstep). `light`: `initial_phase` / `initial_duration` as in `start`; `faults` (test hook)
    applies to the first W seeds. Results come in the order of `seeds`.
    """
    own = pool is None
    pool = pool or SumoPool(scenario, workers=workers, timeout_s=timeout_s)
    try:
        w = pool.workers
        feeder = RowFeeder(pool, seeds, with_ticks=True, **light)
        results: dict[int, RunResult] = {}
        batch = pool.start(feeder.first, batch_size=w, faults=faults, **light)
        while True:
            for _, seed, summary, ticks in feeder.turn_over(batch)[0]:
                assert ticks is not None
                results[seed] = RunResult(seed, summary, ticks)
            if feeder.finished:
                break
            phases = np.asarray(policy(batch), dtype=np.int32)
            batch = pool.tick(phases, min_ready=min_ready)
    finally:
        if own:
            pool.close()
    return [results[int(s)] for s in seeds]
