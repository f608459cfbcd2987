"""Typed messages of the bridge: per-tick batches (numpy, fixed shapes) and per-run summaries.

Shapes: B simulations (batch rows), L controlled lights, N observed lanes and K outbound lanes
per light (padded to the largest light); the paper's junction is L = 1, N = 2 (NS, EW), K = 1.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from sumo_bridge.scenario import Disturbances

LEAVE_LIGHT = -1  # a light's code for "leave it alone" in SumoPool.tick
Reply = tuple[str, Any]  # a worker's reply: (kind, payload); see sumo_bridge.worker


class TickBatch(NamedTuple):
    """Measurements of B simulations at one tick, per controlled light and observed lane, padded
    with zeros past each light's lanes (`SumoPool.layout` says which entries are real). Mask rows
    with `valid`.

    `done` is true once a row's run has ended (or failed, or the row is padding); its other fields
    then hold the last values. `valid` marks a fresh tick of a live run.

    The paper's junction is one light (L = 1) whose two lanes are the directions (N = 2, in the
    order NS, EW): `count`, `heavy` (buses + trucks) and `bus` on the direction's incoming edges,
    `idle` and `co2` SUMO's sums over them (SPEC 4), `phase` SUMO's phase index shown; the other
    lane fields are 0. A network (RESCO.md 4: per lane n of light l, the vehicles on the lane
    whose next traffic light is at most the run's `detection_m` ahead): `count` detected,
    `halting` of them slower than 0.1 m/s, `queue` those with a RESCO wait, `approach` the others,
    `wait` their RESCO waits summed, `speed` their speeds summed, `bus` and `heavy` (bus, coach,
    truck, trailer) by vehicle class; `idle` and `co2` SUMO's own sums over the whole lane
    (lane.getWaitingTime, lane.getCO2Emission), the paper's cost measures; `phase` the green
    shown (action index, -1: none); `out_queue` the RESCO queue of each outbound lane as its
    owner light measures it.
    """

    time: np.ndarray  # (B,) float64, s
    done: np.ndarray  # (B,) bool
    valid: np.ndarray  # (B,) bool
    tick: np.ndarray  # (B,) int32, 1-based decision index (0 before the first)
    weather: np.ndarray  # (B,) bool, weather disturbance active
    pending: np.ndarray  # (B,) int32, insertion backlog
    phase: np.ndarray  # (B, L) int32, the light's phase as its driving codes it
    count: np.ndarray  # (B, L, N) int32
    halting: np.ndarray  # (B, L, N) int32
    queue: np.ndarray  # (B, L, N) int32
    approach: np.ndarray  # (B, L, N) int32
    bus: np.ndarray  # (B, L, N) int32
    heavy: np.ndarray  # (B, L, N) int32
    wait: np.ndarray  # (B, L, N) float64, s
    speed: np.ndarray  # (B, L, N) float64, m/s
    co2: np.ndarray  # (B, L, N) float64, mg/s
    idle: np.ndarray  # (B, L, N) float64, s
    out_queue: np.ndarray  # (B, L, K) int32


LANE_INT = ("count", "halting", "queue", "approach", "bus", "heavy")
LANE_FLOAT = ("wait", "speed", "co2", "idle")
HEAD = struct.Struct("<di?i")  # time, tick, weather, pending: a record's first bytes
CELL = struct.Struct("<6i4d")  # one (light, lane) cell: LANE_INT, then LANE_FLOAT
_CELL_DTYPE = np.dtype([(f, "<i4") for f in LANE_INT] + [(f, "<f8") for f in LANE_FLOAT])


def record_dtype(lights: int, lanes: int, out_lanes: int) -> np.dtype:
    """The packed record of one tick, as a worker sends it: the head (HEAD), phase, the (L, N)
    lane cells (CELL each), out_queue. A run's records decode in one frombuffer."""
    return np.dtype(
        [
            ("time", "<f8"), ("tick", "<i4"), ("weather", "?"), ("pending", "<i4"),
            ("phase", "<i4", (lights,)),
            ("lanes", _CELL_DTYPE, (lights, lanes)),
            ("out_queue", "<i4", (lights, out_lanes)),
        ]
    )  # fmt: skip


def batch_views(records: np.ndarray, done: np.ndarray, valid: np.ndarray) -> TickBatch:
    """A TickBatch whose fields are views into (B,) or (T,) records (record_dtype)."""
    lanes = records["lanes"]
    return TickBatch(
        time=records["time"], done=done, valid=valid, tick=records["tick"],
        weather=records["weather"], pending=records["pending"], phase=records["phase"],
        **{f: lanes[f] for f in LANE_INT + LANE_FLOAT},
        out_queue=records["out_queue"],
    )  # fmt: skip


class RecordBuffer:
    """One tick's record of an (L, N, K) layout, packed in place (padding cells and out lanes
    stay zero unless written): `cell` writes a (light, lane) cell, `pack` the head and phases."""

    def __init__(self, lights: int, lanes: int, out_lanes: int):
        self.dtype = record_dtype(lights, lanes, out_lanes)
        self.buf = bytearray(self.dtype.itemsize)
        self._phase = struct.Struct(f"<{lights}i")
        cells = HEAD.size + self._phase.size
        self.cells, self.lanes = cells, lanes
        self.out = struct.Struct(f"<{lights * out_lanes}i")
        self.out_at = cells + lights * lanes * CELL.size

    def offset(self, light: int, lane: int) -> int:
        """Where cell (light, lane) starts in `buf`."""
        return self.cells + (light * self.lanes + lane) * CELL.size

    def pack(self, t: float, tick: int, weather: bool, pending: int, phase) -> bytes:
        buf = self.buf
        HEAD.pack_into(buf, 0, t, tick, weather, pending)
        self._phase.pack_into(buf, HEAD.size, *phase)
        return bytes(buf)


@dataclass(frozen=True)
class RunSummary:
    """End of one run: the trip-level truth from SUMO itself (SPEC 4, last paragraph).

    A network run's truth adds RESCO's metrics (sumo_bridge.delay.resco_metrics: delay_mean,
    trip_time_mean, waiting_time_mean, throughput, departed, undeparted, resco_undeparted) and
    switches, cum_idle, cum_co2 summed over its lights (`lights` has them per light).

    truth keys: arrived (throughput), loaded, inserted, running_at_end, waiting_at_end (insertion
    backlog left), teleports (total, including collision teleports), teleports_{jam,yield,
    wrong_lane}, collisions, tripinfo_{waiting_time,time_loss,depart_delay}_{sum,mean}
    (s, over the trips in tripinfo), co2_integrated_mg (every vehicle, every 1 s step), and
    pending_{max,mean} (insertion backlog sampled at the decision ticks).
    """

    scenario: str
    seed: int
    sumo_version: str
    n_ticks: int
    end_time: float
    truncated: bool  # stopped by max_ticks / max_time before the network was empty
    truth: dict[str, float] = field(default_factory=dict)
    # accident_{victim,lane,position,stop_time,end,end_time} when the S4 accident happened
    events: dict[str, Any] = field(default_factory=dict)
    retried: bool = False  # a first attempt failed and this is the replayed retry
    # a network run: per controlled light (tls id), switches, cum_idle (s) and cum_co2 (mg/s),
    # the idle and CO2 summed over its lanes and the decision ticks
    lights: dict[str, dict[str, float]] = field(default_factory=dict)

    failed = False


@dataclass(frozen=True)
class RunFailure:
    """A run that failed twice (first attempt and its retry); nothing is dropped silently."""

    scenario: str
    seed: int
    sumo_version: str
    error: str  # the last error, naming scenario and seed
    first_error: str
    n_ticks: int  # ticks delivered before the failure
    failed = True


class BridgeError(RuntimeError):
    """A worker crashed, hung past its timeout or raised; the message names scenario and seed."""

    def __init__(self, message: str, *, scenario: str = "", seed: int = -1, detail: Any = None):
        super().__init__(message)
        self.scenario = scenario
        self.seed = seed
        self.detail = detail


@dataclass(frozen=True)
class RunConfig:
    """Everything a worker needs for one run; small and picklable (no JAX; numpy arrays only in
    the network plans)."""

    scenario: str  # label for messages and records, e.g. "paper/S4"
    seed: int
    net_file: str
    route_files: tuple[str, ...]
    directions: tuple[tuple[str, ...], tuple[str, ...]]  # incoming edges of (NS, EW)
    tls_id: str
    sumo_version: str
    initial_phase: int | None = 2  # set before the first step; None leaves the program alone
    initial_duration: float | None = None  # the rule-based runner also sets 10 s (SPEC 5)
    begin: float = 0.0
    end: float = 3600.0
    time_to_teleport: float = -1.0
    decision_interval: int = 10
    sumo_options: tuple[str, ...] = ()
    disturbances: Disturbances = field(default_factory=Disturbances)
    max_ticks: int | None = None  # stop after this many decision ticks (truncated run)
    max_time: float | None = None  # stop once simulation time reaches this (e.g. DQN's 4000 s)
    measure: bool = True  # False: bare stepping (benchmark baseline), no per-tick records
    # "ordered": per-vehicle values summed in vehicle.getIDList order (the published runner's
    # order); "edge": SUMO's own per-edge sums (edge.getCO2Emission / getWaitingTime), fewer calls.
    # Both match the published traces to the same few ulps (per-vehicle CO2 already differs there),
    # so the cheaper "edge" is the default.
    measure_mode: str = "edge"
    trip_outputs: bool = True  # tripinfo (+ emissions device) and statistics for the truth
    # also sample idle and CO2 after every 1 s step; their sums join the truth (the junction's
    # measure.DirectionMeasure)
    per_second: bool = False
    # where the run's folder of SUMO outputs is made (None: the system's temp dir); a pool gives
    # its own, removed when it closes, so a killed worker's outputs do not outlive the pool
    out_root: str | None = None
    fault: tuple[str, int] | None = None  # test hook: ("raise" | "hang" | "exit", at_tick)
    # A network run (sumo_bridge.lights.GreenLights) when `plans` is not empty: the controlled
    # lights' plans (sumo_bridge.signals.LightPlan, in light order), the yellow time, the
    # detection distance of the RESCO measures and the light policy ("program": the net's own
    # programs run).
    plans: tuple[Any, ...] = ()
    yellow_s: int = 3
    detection_m: float = 200.0
    light_policy: str = "every_tick"
    keep_outputs: bool = False  # tests: leave the run's SUMO outputs in out_root
