"""One libsumo simulation in the calling process: start, step, the light, disturbances (SPEC 3).

libsumo allows one simulation per process at a time; sumo_bridge.worker hosts one in a spawned
process. The step loop reproduces the published runner: while SUMO expects vehicles, step;
t = time; weather update; accident update; on a decision tick (t == next_eval) measure
(sumo_bridge.measure) and return, and the driver's phase is set before the next step. `close`
reads the trip-level truth (sumo_bridge.truth).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
from collections.abc import Callable

from sumo_bridge._libsumo import libsumo
from sumo_bridge.measure import Measure
from sumo_bridge.truth import read_truth
from sumo_bridge.types import LEAVE_LIGHT, RunConfig, RunSummary, TickRecord

# libsumo's simulationStep wraps the C++ step with TraCI step-listener bookkeeping; the bridge
# registers no listeners, so both its loop and the bare baseline call the step itself.
_STEP = getattr(libsumo, "_libsumo_step", libsumo.simulationStep)


class Simulation:
    """One run of one scenario and seed, stepped tick by tick from the calling process."""

    def __init__(self, cfg: RunConfig):
        self.cfg = cfg
        self._outdir: str | None = None
        self._next_eval = cfg.begin + cfg.decision_interval
        self._ticks = 0
        self._time = cfg.begin
        self._measure = Measure(cfg)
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
                truth = read_truth(self._outdir)
                truth["pending_max"] = float(self._measure.pending_max)
                truth["pending_mean"] = self._measure.pending_sum / max(self._ticks, 1)
                if self.cfg.per_second:
                    truth.update(self._measure.per_second_truth())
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

    @property
    def time(self) -> float:
        """Simulation time reached, s."""
        return self._time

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
        second = self._measure.second if cfg.per_second else None
        while expected() > 0:
            if max_time is not None and self._time >= max_time:
                self._truncated = True
                return None
            step()
            t = get_time()
            self._time = t
            if second is not None:
                second(t)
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
                return self._measure(t, self._ticks, self._weather)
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
                stop_victim(victim, best, t, self._events)
            return
        victim = self._victim
        assert victim is not None
        if hold_victim(victim, t, self._stop_time + dist.accident_duration_s, self._events):
            self._acc_state = "over"


def stop_victim(victim: str, position: float, t: float, events: dict) -> None:
    """An accident's victim stops where it is (SPEC 3), recorded in `events`."""
    veh = libsumo.vehicle
    events.update(
        accident_victim=victim,
        accident_lane=veh.getLaneIndex(victim),
        accident_position=position,
        accident_stop_time=t,
    )
    veh.setSpeed(victim, 0.0)
    veh.setSpeedMode(victim, 0)


def hold_victim(victim: str, t: float, end: float, events: dict) -> bool:
    """The stopped victim stays stopped until `end`, then is removed; True once the accident is
    over (removed, or it had left the network), recorded in `events`."""
    veh = libsumo.vehicle
    if t >= end:
        try:
            veh.remove(victim)
            events.update(accident_end="removed", accident_end_time=t)
        except libsumo.TraCIException:
            events.update(accident_end="left", accident_end_time=t)
        return True
    try:
        veh.setSpeed(victim, 0.0)
    except libsumo.TraCIException:  # the victim has left the network: the accident is over
        events.update(accident_end="left", accident_end_time=t)
        return True
    return False


def _inject(kind: str, cfg: RunConfig) -> None:
    """Test hook: fail like a broken simulation would (real process death, hang or exception)."""
    if kind == "raise":
        raise RuntimeError(f"injected fault in {cfg.scenario} seed {cfg.seed}")
    if kind == "hang":
        time.sleep(3600)
    if kind == "exit":
        os._exit(3)
    raise ValueError(f"unknown fault kind {kind!r}")
