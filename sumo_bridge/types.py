"""Typed messages of the bridge: per-tick batches (numpy, fixed shapes) and per-run summaries.

Shapes: B simulations (batch rows), D = 2 directions in the order (NS, EW); on a network, L
controlled lights, N observed lanes and K outbound lanes per light (padded to the largest light).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from sumo_bridge.scenario import Disturbances

NUM_DIRECTIONS = 2
LEAVE_LIGHT = -1  # phase code for "leave the light alone" in SumoPool.tick
Reply = tuple[str, Any]  # a worker's reply: (kind, payload); see sumo_bridge.worker


class TickRecord(NamedTuple):
    """One decision tick of one simulation, as a worker sends it (plain Python scalars)."""

    time: float
    tick: int  # 1-based index of this decision tick in the run
    count: tuple[int, int]
    heavy: tuple[int, int]
    bus: tuple[int, int]
    idle: tuple[float, float]
    co2: tuple[float, float]
    phase_shown: int  # SUMO's current phase index, read after the step (before any set)
    weather: bool
    pending: int  # vehicles waiting for insertion (the insertion backlog)


class TickBatch(NamedTuple):
    """Measurements of B simulations at one lockstep tick (SPEC 3-4). Mask rows with `valid`.

    `done` is true once a row's run has ended (or failed, or the row is padding); its other fields
    then hold the last values. `valid` marks a fresh tick of a live run.
    """

    time: np.ndarray  # (B,) float64, s
    done: np.ndarray  # (B,) bool
    valid: np.ndarray  # (B,) bool
    count: np.ndarray  # (B, D) int32, true vehicles on the direction's incoming edges
    heavy: np.ndarray  # (B, D) int32, buses + trucks there
    bus: np.ndarray  # (B, D) int32, buses there
    idle: np.ndarray  # (B, D) float64, summed waiting time, s
    co2: np.ndarray  # (B, D) float64, summed CO2 emission rate, mg/s
    phase_shown: np.ndarray  # (B,) int32, SUMO's current phase index
    weather: np.ndarray  # (B,) bool, weather disturbance active
    tick: np.ndarray  # (B,) int32, 1-based decision index (0 before the first)
    pending: np.ndarray  # (B,) int32, insertion backlog


class NetTickBatch(NamedTuple):
    """Measurements of B simulations of a network at one tick (per light and lane, padded with
    zeros past each light's lanes; the plans in `SumoPool.plans` say which entries are real).
    `done` and `valid` as in TickBatch.

    Per lane n of light l (RESCO.md 4: the vehicles on the lane whose next traffic light is at
    most the run's `detection_m` ahead): `count` detected, `halting` of them slower than 0.1 m/s,
    `queue` those with a RESCO wait, `approach` the others, `wait` their RESCO waits summed,
    `speed` their speeds summed, `bus` and `heavy` (bus, coach, truck, trailer) by vehicle class.
    `idle` and `co2` are SUMO's own sums over the whole lane (lane.getWaitingTime,
    lane.getCO2Emission), the paper's cost measures. `out_queue`: the RESCO queue of each
    outbound lane as its owner light measures it.
    """

    time: np.ndarray  # (B,) float64, s
    done: np.ndarray  # (B,) bool
    valid: np.ndarray  # (B,) bool
    tick: np.ndarray  # (B,) int32, 1-based decision index (1: the observation at begin)
    weather: np.ndarray  # (B,) bool, weather disturbance active
    pending: np.ndarray  # (B,) int32, insertion backlog
    phase: np.ndarray  # (B, L) int32, current green (action index); -1: no green shown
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


NET_LANE_INT = ("count", "halting", "queue", "approach", "bus", "heavy")
NET_LANE_FLOAT = ("wait", "speed", "co2", "idle")
NET_HEAD = struct.Struct("<di?i")  # time, tick, weather, pending: a network record's first bytes
NET_CELL = struct.Struct("<6i4d")  # one (light, lane) cell: NET_LANE_INT, then NET_LANE_FLOAT
_CELL_DTYPE = np.dtype([(f, "<i4") for f in NET_LANE_INT] + [(f, "<f8") for f in NET_LANE_FLOAT])


def net_record_dtype(lights: int, lanes: int, out_lanes: int) -> np.dtype:
    """The packed record of one network tick, as a worker sends it: the head (NET_HEAD), phase,
    the (L, N) lane cells (NET_CELL each), out_queue. A run's records decode in one frombuffer."""
    return np.dtype(
        [
            ("time", "<f8"), ("tick", "<i4"), ("weather", "?"), ("pending", "<i4"),
            ("phase", "<i4", (lights,)),
            ("lanes", _CELL_DTYPE, (lights, lanes)),
            ("out_queue", "<i4", (lights, out_lanes)),
        ]
    )  # fmt: skip


def net_batch_views(records: np.ndarray, done: np.ndarray, valid: np.ndarray) -> NetTickBatch:
    """A NetTickBatch whose fields are views into (B,) or (T,) records (net_record_dtype)."""
    lanes = records["lanes"]
    return NetTickBatch(
        time=records["time"], done=done, valid=valid, tick=records["tick"],
        weather=records["weather"], pending=records["pending"], phase=records["phase"],
        **{f: lanes[f] for f in NET_LANE_INT + NET_LANE_FLOAT},
        out_queue=records["out_queue"],
    )  # fmt: skip


def empty_batch(b: int) -> TickBatch:
    d = NUM_DIRECTIONS
    return TickBatch(
        time=np.zeros(b, np.float64),
        done=np.zeros(b, bool),
        valid=np.zeros(b, bool),
        count=np.zeros((b, d), np.int32),
        heavy=np.zeros((b, d), np.int32),
        bus=np.zeros((b, d), np.int32),
        idle=np.zeros((b, d), np.float64),
        co2=np.zeros((b, d), np.float64),
        phase_shown=np.full(b, -1, np.int32),
        weather=np.zeros(b, bool),
        tick=np.zeros(b, np.int32),
        pending=np.zeros(b, np.int32),
    )


def write_record(batch: TickBatch, row: int, flat: tuple) -> None:
    """Fill one row of a (mutable, freshly built) batch from a flat record (wire.unpack_record)."""
    (t, tick, c0, c1, k0, k1, b0, b1, i0, i1, x0, x1, phase, weather, pending) = flat
    batch.time[row] = t
    batch.tick[row] = tick
    count, heavy, bus, idle, co2 = batch.count, batch.heavy, batch.bus, batch.idle, batch.co2
    count[row, 0], count[row, 1] = c0, c1
    heavy[row, 0], heavy[row, 1] = k0, k1
    bus[row, 0], bus[row, 1] = b0, b1
    idle[row, 0], idle[row, 1] = i0, i1
    co2[row, 0], co2[row, 1] = x0, x1
    batch.phase_shown[row] = phase
    batch.weather[row] = weather
    batch.pending[row] = pending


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
    # also sample idle and CO2 after every 1 s step; their sums join the truth (measure.Measure)
    per_second: bool = False
    # where the run's folder of SUMO outputs is made (None: the system's temp dir); a pool gives
    # its own, removed when it closes, so a killed worker's outputs do not outlive the pool
    out_root: str | None = None
    fault: tuple[str, int] | None = None  # test hook: ("raise" | "hang" | "exit", at_tick)
    # A network run (sumo_bridge.netsim) when `plans` is not empty: the controlled lights' plans
    # (sumo_bridge.signals.LightPlan, in light order), the yellow time, the detection distance
    # of the RESCO measures and the light policy ("program": the net's own programs run).
    plans: tuple[Any, ...] = ()
    yellow_s: int = 3
    detection_m: float = 200.0
    light_policy: str = "every_tick"
    keep_outputs: bool = False  # tests: leave the run's SUMO outputs in out_root
