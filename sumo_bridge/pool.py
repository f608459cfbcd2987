"""A supervised pool of libsumo worker processes, stepped in lockstep or streamed.

Each worker (sumo_bridge.slots) hosts one simulation at a time. `tick(actions) -> TickBatch`
takes a code per row and light, (B, L), and has fixed shapes (B,), (B, L), (B, L, N) and
(B, L, K), where B is the batch size given to `start` (at most the number of workers; rows beyond
the seeds are padding, done from the start) and `layout` the scenario's (sumo_bridge.layouts): the
paper junction is one light of SUMO phase codes with its two directions as lanes; on a network
the codes are greens, and `plans` holds the controlled lights' signal plans (None for the
junction). Rows whose runs ended are masked (`done`), never dropped, so the controller sees the
same shapes from the first tick to the last.
In lockstep (`min_ready=None`) every running row answers each call; streaming (`min_ready=k`)
returns as soon as k rows have, and the others are still stepping (neither valid nor done).
`launch(row, seed)` starts a new run in a row whose run has ended; its first tick arrives with a
later call (sumo_bridge.feeder runs any number of seeds that way).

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
thread that outlives it, e.g. the main thread). Workers are not bound to a scenario:
`set_scenario` switches the pool between runs.

Per tick the codes go down and a fixed-layout record comes up (sumo_bridge.wire), each one
read syscall. The junction's measurement per tick (SPEC 4, sumo_bridge.measure) is "edge"
(per-edge aggregates, the default) or "ordered" (the published summation order); a network's is
RESCO's. With no more workers than cores, a worker polls for `spin_s` before it
sleeps on its pipe (SPIN_S). Supervision, streaming and the per-tick bookkeeping share the pool's
state, so they stay in one module; what differs per kind of scenario is its layout.
"""

from __future__ import annotations

import logging
import os
import tempfile
import weakref
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from sumo_bridge.generate import (
    SumoFiles,
    build_scenario,
    check_network,
    day_files,
    sumo_version,
)
from sumo_bridge.layouts import Layout
from sumo_bridge.netscenario import signal_plans
from sumo_bridge.runs import Run
from sumo_bridge.scenario import Scenario
from sumo_bridge.slots import SPIN_S, Slot, Waiting, stop_all
from sumo_bridge.types import (
    LEAVE_LIGHT,
    BridgeError,
    Reply,
    RunConfig,
    RunFailure,
    RunSummary,
    TickBatch,
)

log = logging.getLogger("sumo_bridge")


def action_phases(scenario: Scenario, actions: np.ndarray, set_mask: np.ndarray | None = None):
    """Map the junction's actions (B,) (0 = NS green, 1 = EW green) to its light's SUMO phase
    indices (B, 1), the codes `tick` takes; -1 where not `set_mask`."""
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
    return phases.astype(np.int32)[:, None]


# the pool's own options that every run's config carries
_RUN_OPTIONS = ("max_ticks", "max_time", "measure_mode", "trip_outputs", "per_second", "out_root",
                "keep_outputs")  # fmt: skip
DETECTION_M = 200.0  # a network run's default detection distance (RESCO's learners, max-pressure)
LIGHT_POLICIES = ("every_tick", "on_switch", "program")


def _light(
    network: bool,
    initial_phase: int | str | None,
    initial_duration: float | None,
    detection_m: float | None,
    light_policy: str | None,
) -> dict[str, Any]:
    """RunConfig overrides for the lights: the junction's initial light ("scenario": the
    scenario's phase), a network's detection distance and light policy."""
    if not network:
        if detection_m is not None or light_policy is not None:
            raise ValueError("detection_m and light_policy are options of a network scenario")
        overrides: dict[str, Any] = {"initial_duration": initial_duration}
        if initial_phase != "scenario":
            overrides["initial_phase"] = initial_phase
        return overrides
    if initial_phase != "scenario" or initial_duration is not None:
        raise ValueError(
            "initial_phase and initial_duration are the junction's options; a network run "
            "starts every light in its green 0"
        )
    policy = "every_tick" if light_policy is None else light_policy
    if policy not in LIGHT_POLICIES:
        raise ValueError(f"light_policy: expected one of {LIGHT_POLICIES}, got {light_policy!r}")
    d = DETECTION_M if detection_m is None else float(detection_m)
    if not d > 0:
        raise ValueError(f"detection_m: expected > 0, got {detection_m}")
    return {"detection_m": d, "light_policy": policy}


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
        keep_outputs: bool = False,
        per_second: bool = False,
    ):
        if workers < 1:
            raise ValueError(f"workers: expected >= 1, got {workers}")
        if timeout_s <= 0:
            raise ValueError(f"timeout_s: expected > 0, got {timeout_s}")
        if measure_mode not in ("ordered", "edge"):
            raise ValueError(f"measure_mode: expected 'ordered' or 'edge', got {measure_mode!r}")
        self._cache_dir = cache_dir
        self._rows: list[Run | None] = []  # one per batch row; None: padding, never used
        self.set_scenario(scenario)
        self.timeout_s = float(timeout_s)
        self.max_ticks = max_ticks
        self.max_time = max_time
        self.measure_mode = measure_mode
        self.trip_outputs = trip_outputs
        self.per_second = bool(per_second)  # idle and CO2 also sampled every 1 s (RunConfig)
        # a network run leaves its SUMO outputs in out_root until close (summary.events["outputs"])
        self.keep_outputs = keep_outputs
        if spin_s is None:  # spinning only pays while no worker waits for a core
            spin_s = SPIN_S if workers <= (os.cpu_count() or 1) else 0.0
        if spin_s < 0:
            raise ValueError(f"spin_s: expected >= 0, got {spin_s}")
        self.spin_s = float(spin_s)
        self.sumo_version = sumo_version()
        self.errors: list[BridgeError] = []
        self._slots: list[Slot | None] = [None] * workers
        self._batch: TickBatch | None = None
        # Per-tick bookkeeping, kept up to date instead of rescanned: the rows whose fresh record
        # waits for a phase, and the rows whose worker has an outstanding message.
        self._ready: list[int] = []
        self._waiting = Waiting()
        self._closed = False
        # the runs' SUMO output folders go here; a killed worker cannot remove its own
        self.out_root = tempfile.mkdtemp(prefix="sumo_bridge_pool_")
        self._finalizer = weakref.finalize(self, stop_all, self._slots, self.out_root)
        for i in range(workers):
            self._slots[i] = Slot(self.spin_s)

    # -- context management ----------------------------------------------------------------

    def __enter__(self) -> SumoPool:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Shut every worker down (graceful close, then terminate/kill) and remove the runs'
        output folders; idempotent."""
        self._closed = True
        stop_all(self._slots, self.out_root)

    def set_scenario(self, scenario: Scenario) -> None:
        """Run `scenario` from the next start/launch on (the workers are not scenario-bound; no
        run may be live)."""
        if self._rows and not self.all_done:
            raise RuntimeError("set_scenario() while runs are still live")
        self.files: SumoFiles = build_scenario(scenario, self._cache_dir)
        # the controlled lights' plans (light order) of a network scenario; None: the junction
        self.plans = signal_plans(scenario) if scenario.is_network else None
        if self.plans is None:
            self.num_phases = check_network(scenario, self.files.net_file)
            self.layout = Layout.junction(self.num_phases, len(scenario.directions))
        else:
            self.layout = Layout.network(self.plans)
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

    def idle_slots(self, what: str) -> list[Slot]:
        """The worker slots, for `what` runs that drive them directly (sumo_bridge.floors)."""
        if self._rows and not self.all_done:
            raise RuntimeError(f"{what} runs while runs are still live")
        return [s for s in self._slots if s is not None]

    # -- runs --------------------------------------------------------------------------------

    def run_config(self, seed: int, **overrides: Any) -> RunConfig:
        sc, files = self.scenario, day_files(self.scenario, self.files, seed)
        network = self.plans is not None
        cfg = RunConfig(
            scenario=sc.label,
            seed=int(seed),
            net_file=files.net_file,
            route_files=files.route_files,
            directions=sc.directions,  # type: ignore[arg-type]
            tls_id="" if sc.signal is None else sc.signal.tls_id,
            sumo_version=self.sumo_version,
            initial_phase=None if sc.signal is None else sc.signal.start_phase,
            begin=sc.simulation.begin,
            end=sc.simulation.end,
            time_to_teleport=sc.simulation.time_to_teleport,
            decision_interval=sc.simulation.decision_interval,
            sumo_options=sc.simulation.sumo_options,
            disturbances=sc.disturbances,
            plans=self.plans or (),
            yellow_s=sc.signals.yellow_s if network else 3,  # type: ignore[union-attr]
            **{option: getattr(self, option) for option in _RUN_OPTIONS},
        )
        return replace(cfg, **overrides)

    @property
    def program_light(self) -> dict[str, Any]:
        """The `start`/`launch` options that leave the lights to the net's own programs."""
        return {"light_policy": "program"} if self.plans is not None else {"initial_phase": None}

    def program_config(self, seed: int, **overrides: Any) -> RunConfig:
        """A run with the lights left to the net's own programs (the benchmark floors)."""
        return self.run_config(seed, **self.program_light, **overrides)

    def start(
        self,
        seeds: Sequence[int],
        *,
        batch_size: int | None = None,
        initial_phase: int | str | None = "scenario",
        initial_duration: float | None = None,
        detection_m: float | None = None,
        light_policy: str | None = None,
        faults: dict[int, tuple[str, int, int]] | None = None,
    ) -> TickBatch:
        """Start one run per seed (row i = seeds[i]) and return the first tick.

        Junction (first tick at t = interval): the initial light is set before the first step,
        `initial_phase` (default: the scenario's, EW green; None leaves the program alone) and
        optionally `initial_duration` (s). Network (first tick: the observation at begin, every
        light in green 0): `detection_m` (default 200 m) and `light_policy` ("every_tick"
        (default) or "on_switch": the driver's greens, RESCO's protocol; "program": the net's
        own programs, actions ignored). Rows from len(seeds) to batch_size are padding, done
        from the start. `faults` is a test hook: row -> (kind "raise" | "hang" | "exit",
        at_tick, number of attempts it hits).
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
        overrides = _light(
            self.plans is not None, initial_phase, initial_duration, detection_m, light_policy
        )
        faults = faults or {}
        self._rows = [None] * b
        self._ready = []
        batch = self.layout.empty(b)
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
        detection_m: float | None = None,
        light_policy: str | None = None,
    ) -> None:
        """Start a new run of `seed` in batch row `row`, whose last run has ended (streaming);
        the light options as in `start`.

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
        overrides = _light(
            self.plans is not None, initial_phase, initial_duration, detection_m, light_policy
        )
        self._launch(row, self.run_config(seed, **overrides), None)

    def result(self, row: int) -> RunSummary | RunFailure:
        """The summary (or failure) of the run that last ended in batch row `row`."""
        r = self._row(row)
        if r is None or not r.done or r.result is None:
            raise RuntimeError(f"result(): row {row} has no finished run")
        return r.result

    def ticks(self, row: int) -> dict[str, np.ndarray]:
        """The ticks delivered by the run in batch row `row` (so far, if it is running), decoded
        in one call: the batch's fields with a leading T (`valid` all true, `done` all false) and
        "phase_set" (T,) or (T, L), the codes sent after each tick (-1 also where none was sent
        yet)."""
        r = self._row(row)
        if r is None or self._batch is None:
            raise RuntimeError(f"ticks(): row {row} holds no run")
        return self.layout.decode(r.records, r.phases, self._batch)

    def _row(self, row: int) -> Run | None:
        return self._rows[row] if self._rows and 0 <= row < len(self._rows) else None

    def _launch(self, i: int, cfg: RunConfig, faults: tuple[str, int, int] | None) -> None:
        assert self._batch is not None
        self._rows[i] = Run(cfg, faults)
        self._batch.done[i] = False
        self._send(i, ("start", self._rows[i].config()))

    def tick(self, actions: np.ndarray | Sequence, min_ready: int | None = None) -> TickBatch:
        """Set the lights of each row that was valid in the last batch and step it to its next
        decision; the other rows' entries are ignored. `actions` is (B, L) int, a code per light
        (the junction's SUMO phase, `action_phases`; a network's green, its action index), -1 =
        leave the light alone.

        Lockstep (`min_ready=None`): wait for every running row. Streaming (`min_ready=k`):
        return once k rows have answered (fewer if fewer are running), with every other answer
        that has already arrived; the rows still stepping are neither valid nor done.
        """
        if self._batch is None:
            raise RuntimeError("tick() before start()")
        if min_ready is not None and min_ready < 1:
            raise ValueError(f"min_ready: expected None or >= 1, got {min_ready}")
        ready = self._ready
        codes = self.layout.codes(np.asarray(actions), self._batch.done.shape[0], ready)
        self._ready = []
        rows, slots, send, wait_s = self._rows, self._slots, self._waiting.send, self.timeout_s
        for i in ready:
            rows[i].phases.append(codes[i])  # type: ignore[union-attr]
            send(i, slots[i], ("tick", codes[i]), wait_s)  # type: ignore[arg-type]
        running = len(self._waiting)  # every running row now has an outstanding message
        return self._collect(running if min_ready is None else min(min_ready, running))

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
        slot = self._slots[i]
        assert slot is not None
        self._waiting.send(i, slot, msg, self.timeout_s if timeout_s is None else timeout_s)

    def _collect(self, need: int) -> TickBatch:
        """Replies of at least `need` outstanding rows, applied; the batch as a copy."""
        batch = self._batch
        assert batch is not None
        batch.valid[:] = False
        for i, (kind, payload) in self._waiting.gather(need):
            while kind in ("crash", "hang", "error"):
                kind, payload = self._recover(i, kind, payload)
            self._apply(i, kind, payload)
        return type(batch)(*(a.copy() for a in batch))

    def _replace_worker(self, i: int) -> None:
        slot = self._slots[i]
        if slot is not None:
            self._waiting.forget(slot)  # its fd number is about to be reused
            slot.kill()
        self._slots[i] = Slot(self.spin_s)

    def _recover(self, i: int, kind: str, payload: Any) -> Reply:
        """Record the error, replace the worker, and replay the run once; else record failure."""
        row = self._rows[i]
        assert row is not None
        err = row.error(kind, payload)
        self.errors.append(err)
        log.error("%s", err)
        self._replace_worker(i)
        if row.attempt >= 2:
            return ("failed", err)
        row.first_error = str(err)
        n = len(row.phases) + 1
        self._send(i, row.replay(), self.timeout_s * (2 + n / 20))
        return row.replayed(self._waiting.reply_of(self._slots[i]))  # type: ignore[arg-type]

    def _apply(self, i: int, kind: str, payload: Any) -> None:
        row, batch = self._rows[i], self._batch
        assert row is not None and batch is not None
        if kind == "rec":
            row.records.append(payload)
            self.layout.write(batch, i, payload)
            batch.valid[i] = True
            self._ready.append(i)
        elif kind == "done":
            row.end(payload)
            batch.done[i] = True
        elif kind == "failed":
            row.fail(str(payload), self.sumo_version)
            batch.done[i] = True
        else:
            raise BridgeError(f"unexpected worker reply {kind!r}", scenario=row.cfg.scenario)
