"""What an observation or reward function sees: one light's arrays at one decision (numpy only).

`LightTick` (the project's conventions, a scenario by name): RESCO's per-lane measures of the
pool's `TickBatch` (sumo_bridge.types), cut to the light's own lanes, after the sensor channel
when the disturbances ask for noise. `SumoRLTick` (sumo-rl mode, sumo_bridge.env.sumorl): the
quantities sumo-rl 1.4.5's TrafficSignal reads, measured in the worker. Both carry the light's
static facts (`LightInfo`) and its green timing, so a function needs nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

MIN_GAP = 2.5  # m, SUMO's default minGap (sumo-rl's TrafficSignal.MIN_GAP)
VEHICLE_LENGTH = 5.0  # m, SUMO's default passenger length: a lane's capacity in the default mode


@dataclass(frozen=True)
class LightInfo:
    """One agent's light: static facts (shapes: P greens, N lanes, K outbound lanes)."""

    tls_id: str
    greens: tuple[str, ...]  # (P,) signal states, action order
    lanes: tuple[str, ...]  # (N,) observed incoming lanes
    out_lanes: tuple[str, ...]  # (K,)
    inbound: np.ndarray  # (P, N) int: lane counts in action p's movements (RESCO's lane sets)
    outbound: np.ndarray  # (P, K) int
    capacity: np.ndarray  # (N,) vehicles a lane's observed stretch holds (default mode)
    speed_limit: np.ndarray  # (N,) m/s, the lanes' speed limits (default mode's average-speed)
    min_green: float  # s
    yellow: float  # s

    @property
    def num_greens(self) -> int:
        return len(self.greens)


class LightTick(NamedTuple):
    """One light at one decision, the project's (RESCO's) measures over its own lanes."""

    info: LightInfo
    time: float  # s
    green: int  # the green shown (action index)
    since_switch: float  # s since the light's green last changed (from the episode's start)
    count: np.ndarray  # (N,) detected vehicles (within the detection distance)
    halting: np.ndarray  # (N,) of them slower than 0.1 m/s
    queue: np.ndarray  # (N,) RESCO's queue (vehicles with a RESCO wait)
    approach: np.ndarray  # (N,) the others
    wait: np.ndarray  # (N,) RESCO's accumulated waits, s
    speed: np.ndarray  # (N,) sum of speeds, m/s
    bus: np.ndarray  # (N,)
    heavy: np.ndarray  # (N,)
    co2: np.ndarray  # (N,) SUMO's lane sums, mg/s
    idle: np.ndarray  # (N,) SUMO's lane waiting-time sums, s
    out_queue: np.ndarray  # (K,) RESCO queue of the outbound lanes


class SumoRLTick(NamedTuple):
    """One light at one decision, what sumo-rl 1.4.5's TrafficSignal reads (sumo-rl mode)."""

    info: LightInfo
    time: float  # s
    green: int  # sumo-rl's green_phase (the green chosen, shown after the yellow)
    since_switch: float  # sumo-rl's time_since_last_phase_change, s
    vehicles: np.ndarray  # (N,) lane.getLastStepVehicleNumber
    halting: np.ndarray  # (N,) lane.getLastStepHaltingNumber
    vehicle_length: np.ndarray  # (N,) lane.getLastStepLength (mean length), m
    lane_length: np.ndarray  # (N,) lane.getLength, m
    acc_wait: np.ndarray  # (N,) sumo-rl's per-lane accumulated waiting time (its bookkeeping)
    speed_ratio: np.ndarray  # (N,) sum over the lane's vehicles of speed / allowed speed
    out_vehicles: int  # vehicles on the outbound lanes (sumo-rl's pressure)
