"""One libsumo simulation: stepping, disturbances (SPEC 3), measurement (SPEC 4), run summary.

`Simulation` runs in the calling process (libsumo allows one simulation per process at a time);
`worker_main` wraps it in a spawned worker process that speaks small typed messages over two pipes.
The step loop reproduces the published runner: while SUMO expects vehicles, step; t = time;
weather update; accident update; on a decision tick (t == next_eval) measure and return, and the
driver's phase is set before the next step.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import re
import select
import shutil
import signal
import sys
import tempfile
import time
import traceback
import xml.etree.ElementTree as ET
from collections.abc import Callable
from multiprocessing.connection import Connection

import numpy as np

from sumo_bridge import wire
from sumo_bridge._libsumo import libsumo
from sumo_bridge.types import LEAVE_LIGHT, RunConfig, RunSummary, TickRecord

# libsumo's simulationStep wraps the C++ step with TraCI step-listener bookkeeping (~2 us a step);
# the bridge registers no listeners, so both its loop and the bare baseline call the step itself.
_STEP = getattr(libsumo, "_libsumo_step", libsumo.simulationStep)
HEAVY_TYPES = {"bus": 2, "truck": 1}  # vehicle type id -> class code (0 = other)


class Simulation:
    """One run of one scenario and seed, stepped tick by tick from the calling process."""

    def __init__(self, cfg: RunConfig):
        self.cfg = cfg
        self._outdir: str | None = None
        self._next_eval = cfg.begin + cfg.decision_interval
        self._ticks = 0
        self._time = cfg.begin
        self._kind: dict[str, int] = {}
        self._edge_dir = [(e, d) for d, edges in enumerate(cfg.directions) for e in edges]
        self._pending_sum = 0
        self._pending_max = 0
        dist = cfg.disturbances
        self._weather = False
        self._acc_state = "armed" if dist.accident else "off"  # off/armed/active/over
        self._victim: str | None = None
        self._stop_time = 0.0
        self._lane_len = 0.0
        self._running = False
        self._truncated = False
        self._events: dict[str, object] = {}
        self._version = cfg.sumo_version

    # -- lifecycle ---------------------------------------------------------------------------

    def command(self) -> list[str]:
        cfg, out = self.cfg, self._outdir
        assert out is not None
        cmd = [
            "sumo",
            "--net-file", cfg.net_file,
            "--route-files", ",".join(cfg.route_files),
            "--begin", repr(cfg.begin),
            "--end", repr(cfg.end),
            "--time-to-teleport", repr(cfg.time_to_teleport),
            "--no-step-log", "--no-warnings",
            "--seed", str(cfg.seed),
        ]  # fmt: skip
        if cfg.trip_outputs:
            cmd += [
                "--tripinfo-output", os.path.join(out, "tripinfo.xml"),
                "--tripinfo-output.write-unfinished", "true",
                "--device.emissions.probability", "1",
                "--statistic-output", os.path.join(out, "statistics.xml"),
            ]  # fmt: skip
        return cmd + list(cfg.sumo_options)

    def start(self, advance: bool = True) -> TickRecord | None:
        """Start SUMO, set the initial light, step to the first decision tick (if `advance`)."""
        cfg = self.cfg
        self._outdir = tempfile.mkdtemp(prefix=f"sumo_bridge_{cfg.seed}_", dir=cfg.out_root)
        libsumo.start(self.command())
        self._running = True
        # the version actually running (eclipse-sumo and libsumo are pinned to the same release)
        self._version = libsumo.getVersion()[1].removeprefix("SUMO ").strip()
        if cfg.initial_phase is not None:
            libsumo.trafficlight.setPhase(cfg.tls_id, cfg.initial_phase)
        if cfg.initial_duration is not None:
            libsumo.trafficlight.setPhaseDuration(cfg.tls_id, cfg.initial_duration)
        if cfg.disturbances.accident:
            self._lane_len = libsumo.lane.getLength(f"{cfg.disturbances.accident_edge}_0")
        return self._advance() if advance else None

    def tick(self, phase: int) -> TickRecord | None:
        """Set `phase` (LEAVE_LIGHT = -1: leave it), step to the next decision; None once done."""
        if not self._running:
            raise RuntimeError(f"{self.cfg.scenario} seed {self.cfg.seed}: simulation not running")
        if phase != LEAVE_LIGHT:
            libsumo.trafficlight.setPhase(self.cfg.tls_id, phase)
        return self._advance()

    def run_to_end(self, beat: Callable[[], None] | None = None) -> int:
        """Step with the light untouched until the network is empty (bare baseline); steps.
        `beat` (the relay floor): called after the step that reaches each decision tick."""
        steps = 0
        step, expected = _STEP, libsumo.simulation.getMinExpectedNumber
        if beat is None:  # the baseline's loop stays as bare as it can be: no tick counting
            while expected() > 0:
                step()
                steps += 1
        else:
            every = self._steps_per_tick()
            while expected() > 0:
                step()
                steps += 1
                if steps % every == 0:
                    beat()
        self._time = libsumo.simulation.getTime()
        return steps

    def _steps_per_tick(self) -> int:
        interval, dt = self.cfg.decision_interval, libsumo.simulation.getDeltaT()
        every = round(interval / dt)
        if every < 1 or abs(every * dt - interval) > 1e-9:
            raise ValueError(
                f"decision interval {interval} s is not a whole number of {dt} s steps"
            )
        return every

    def close(self) -> RunSummary:
        """Close SUMO (flushes its outputs) and read the trip-level truth."""
        if self._running:
            libsumo.close()
            self._running = False
        truth: dict[str, float] = {}
        try:
            if self.cfg.trip_outputs and self._outdir is not None:
                truth = _read_truth(self._outdir)
                truth["pending_max"] = float(self._pending_max)
                truth["pending_mean"] = self._pending_sum / max(self._ticks, 1)
        finally:
            self.cleanup()
        return RunSummary(
            scenario=self.cfg.scenario,
            seed=self.cfg.seed,
            sumo_version=self._version,
            n_ticks=self._ticks,
            end_time=self._time,
            truncated=self._truncated,
            truth=truth,
            events=dict(self._events),
        )

    def cleanup(self) -> None:
        if self._running:
            with contextlib.suppress(Exception):
                libsumo.close()
            self._running = False
        if self._outdir is not None:
            shutil.rmtree(self._outdir, ignore_errors=True)
            self._outdir = None

    # -- stepping ----------------------------------------------------------------------------

    def _advance(self) -> TickRecord | None:
        cfg = self.cfg
        if cfg.max_ticks is not None and self._ticks >= cfg.max_ticks:
            self._truncated = True
            return None
        step, expected = _STEP, libsumo.simulation.getMinExpectedNumber
        get_time = libsumo.simulation.getTime
        dist = cfg.disturbances
        max_time = cfg.max_time
        next_eval = self._next_eval
        per_step = dist.weather or self._acc_state in ("armed", "active")
        while expected() > 0:
            if max_time is not None and self._time >= max_time:
                self._truncated = True
                return None
            step()
            t = get_time()
            self._time = t
            if per_step:
                if dist.weather:
                    self._weather = dist.weather_start <= t < dist.weather_end
                if self._acc_state in ("armed", "active"):
                    self._accident(t)
            if t == next_eval:
                self._next_eval += cfg.decision_interval
                self._ticks += 1
                if cfg.fault is not None and cfg.fault[1] == self._ticks:
                    _inject(cfg.fault[0], cfg)
                return self._measure(t)
        return None

    def _accident(self, t: float) -> None:
        """SPEC 3: victim = the furthest vehicle in the window at the lane end; stop, remove."""
        dist, veh = self.cfg.disturbances, libsumo.vehicle
        if self._acc_state == "armed":
            if t < dist.accident_arm_time:
                return
            best, victim = -1.0, None
            threshold = self._lane_len - dist.accident_window_m
            on_edge = set(libsumo.edge.getLastStepVehicleIDs(dist.accident_edge))
            if not on_edge:
                return
            for v in veh.getIDList():  # list order: the first wins ties (strict >)
                if v in on_edge:
                    pos = veh.getLanePosition(v)
                    if pos >= threshold and pos > best:
                        best, victim = pos, v
            if victim is not None:
                self._victim, self._stop_time, self._acc_state = victim, t, "active"
                self._events.update(
                    accident_victim=victim,
                    accident_lane=veh.getLaneIndex(victim),
                    accident_position=best,
                    accident_stop_time=t,
                )
                veh.setSpeed(victim, 0.0)
                veh.setSpeedMode(victim, 0)
            return
        victim = self._victim
        assert victim is not None
        if t >= self._stop_time + dist.accident_duration_s:
            try:
                veh.remove(victim)
                self._events.update(accident_end="removed", accident_end_time=t)
            except libsumo.TraCIException:
                self._events.update(accident_end="left", accident_end_time=t)
            self._acc_state = "over"
            return
        try:
            veh.setSpeed(victim, 0.0)
        except libsumo.TraCIException:  # the victim has left the network: the accident is over
            self._acc_state = "over"
            self._events.update(accident_end="left", accident_end_time=t)

    def _measure(self, t: float) -> TickRecord:
        """SPEC 4: counts and sums over the incoming edges, summed in vehicle.getIDList order
        ("ordered") or by SUMO per edge ("edge"). Vehicle class is the vehicle's type id."""
        veh, edge = libsumo.vehicle, libsumo.edge
        where: dict[str, int] = {}
        count, heavy, bus = [0, 0], [0, 0], [0, 0]
        idle, co2 = [0.0, 0.0], [0.0, 0.0]
        if self.cfg.measure_mode == "edge":
            kind_of = self._kind
            for e, d in self._edge_dir:
                ids = edge.getLastStepVehicleIDs(e)
                if not ids:
                    continue
                count[d] += len(ids)
                for v in ids:
                    k = kind_of.get(v)
                    if k is None:
                        k = kind_of[v] = HEAVY_TYPES.get(veh.getTypeID(v), 0)
                    if k:
                        heavy[d] += 1
                        if k == 2:
                            bus[d] += 1
                idle[d] += edge.getWaitingTime(e)
                co2[d] += edge.getCO2Emission(e)
        else:
            for e, d in self._edge_dir:
                for v in edge.getLastStepVehicleIDs(e):
                    where[v] = d
        if where:
            kind_of, get_wait, get_co2 = self._kind, veh.getWaitingTime, veh.getCO2Emission
            for v in veh.getIDList():
                d = where.get(v)
                if d is None:
                    continue
                count[d] += 1
                k = kind_of.get(v)
                if k is None:
                    k = kind_of[v] = HEAVY_TYPES.get(veh.getTypeID(v), 0)
                if k:
                    heavy[d] += 1
                    if k == 2:
                        bus[d] += 1
                idle[d] += get_wait(v)
                co2[d] += get_co2(v)
        pending = len(libsumo.simulation.getPendingVehicles())
        self._pending_sum += pending
        self._pending_max = max(self._pending_max, pending)
        return TickRecord(
            time=t,
            tick=self._ticks,
            count=(count[0], count[1]),
            heavy=(heavy[0], heavy[1]),
            bus=(bus[0], bus[1]),
            idle=(idle[0], idle[1]),
            co2=(co2[0], co2[1]),
            phase_shown=libsumo.trafficlight.getPhase(self.cfg.tls_id),
            weather=self._weather,
            pending=pending,
        )


def _inject(kind: str, cfg: RunConfig) -> None:
    """Test hook: fail like a broken simulation would (real process death, hang or exception)."""
    if kind == "raise":
        raise RuntimeError(f"injected fault in {cfg.scenario} seed {cfg.seed}")
    if kind == "hang":
        time.sleep(3600)
    if kind == "exit":
        os._exit(3)
    raise ValueError(f"unknown fault kind {kind!r}")


# One pass over tripinfo.xml: the attributes come in SUMO's fixed order, the emissions device's
# element right after each trip's opening tag (a trip without it is not matched and is caught by
# the count check below).
_TRIP = re.compile(
    rb'departDelay="([^"]*)" arrival="([^"]*)"[^>]*waitingTime="([^"]*)"[^>]*timeLoss="([^"]*)"'
    rb'[^>]*>\s*<emissions [^>]*CO2_abs="([^"]*)"'
)


def _read_truth(outdir: str) -> dict[str, float]:
    """Trip-level truth from tripinfo (one regex pass: 10x faster than ElementTree here) and the
    statistics output."""
    truth: dict[str, float] = {}
    with open(os.path.join(outdir, "tripinfo.xml"), "rb") as f:
        data = f.read()
    start = data.find(b"<tripinfos")
    data = data[start:] if start >= 0 else data
    n = data.count(b"<tripinfo ")
    trips = _TRIP.findall(data)
    if len(trips) != n:
        raise RuntimeError(
            f"tripinfo.xml: {n} trips but {len(trips)} complete records; cannot read it"
        )
    delay, arrival, wait, loss, co2 = np.asarray(trips, dtype=np.float64).reshape(-1, 5).T
    truth.update(
        trips=float(n),
        arrived=float(np.count_nonzero(arrival >= 0)),
        tripinfo_waiting_time_sum=float(wait.sum()),
        tripinfo_time_loss_sum=float(loss.sum()),
        tripinfo_depart_delay_sum=float(delay.sum()),
        tripinfo_waiting_time_mean=float(wait.sum()) / max(n, 1),
        tripinfo_time_loss_mean=float(loss.sum()) / max(n, 1),
        tripinfo_depart_delay_mean=float(delay.sum()) / max(n, 1),
        co2_integrated_mg=float(co2.sum()),
    )
    root = ET.parse(os.path.join(outdir, "statistics.xml")).getroot()
    v, tp, sf = root.find("vehicles"), root.find("teleports"), root.find("safety")
    if v is not None:
        truth.update(
            loaded=float(v.get("loaded", "0")),
            inserted=float(v.get("inserted", "0")),
            running_at_end=float(v.get("running", "0")),
            waiting_at_end=float(v.get("waiting", "0")),
        )
    if tp is not None:
        # total includes collision teleports (SUMO's collision.action default); jam teleports are
        # off (time-to-teleport -1)
        truth["teleports"] = float(tp.get("total", "0"))
        for key, attr in (("jam", "jam"), ("yield", "yield"), ("wrong_lane", "wrongLane")):
            truth[f"teleports_{key}"] = float(tp.get(attr, "0"))
    if sf is not None:
        truth["collisions"] = float(sf.get("collisions", "0"))
    return truth


# ----------------------------------------------------------------------------------------------
# The worker process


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
    """Serve one run at a time: ("start", RunConfig) | ("tick", phase) | ("replay", cfg, phases)
    | ("bare", cfg, relay) | ("probe",) | ("close",). Replies: ("rec", TickRecord) | ("done",
    RunSummary) | ("recs", ([packed records], summary)) | ("error", traceback text) | ...
    Frames per sumo_bridge.wire: requests come on `down`, replies go on `up`. Ctrl-C is the
    parent's to handle; the worker ignores SIGINT.
    `spin_s`: how long to poll for the next message before sleeping (see SumoPool)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent()
    fd, out = down.fileno(), up.fileno()
    poller = select.poll()
    poller.register(fd, select.POLLIN)
    sim: Simulation | None = None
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
                packed = [wire.pack_record(r) if r is not None else None for r in recs]
                reply = ("recs", (packed, summary))
            elif op == "probe":
                reply = ("probe", {"pid": os.getpid(), "modules": sorted(sys.modules)})
            elif op == "bare":
                sim = Simulation(msg[1])
                sim.start(advance=False)
                steps = sim.run_to_end(_beat(fd, out, poller, spin_s) if msg[2] else None)
                sim.cleanup()
                reply = ("bare", (steps, sim._time))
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
    if sim is not None:
        sim.cleanup()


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


def _step_reply(sim: Simulation, rec: TickRecord | None) -> tuple:
    if rec is not None:
        return ("rec", rec)
    return ("done", sim.close())
