"""The paper's junction as an environment: one agent (its light), two actions (0 = NS green, 1 = EW
green: the scenario's `action_phases`, SUMO phase codes), its two directions as the light's lanes.

The junction is measured per direction (SPEC 4): vehicle count, buses, heavy vehicles, CO2 and
SUMO's summed waiting time; so its tick's `wait` is that summed waiting time (diff-waiting-time
and wait_norm use it), its halting, queue and approach are 0, and a direction's capacity is its
incoming edges' lanes' length / (2.5 m + 5 m). With noise (S1-S4) the count is the sensor's
(traffic_control.sensor.observe, keys as the sweep's junction wiring draws them).
"""

from __future__ import annotations

import numpy as np

from sumo_bridge.env.options import EnvOptions, lane_facts
from sumo_bridge.env.ticks import MIN_GAP, VEHICLE_LENGTH, LightInfo, LightTick
from sumo_bridge.scenario import DIRECTIONS, Scenario


def junction_info(scenario: Scenario, net_file: str, opts: EnvOptions) -> LightInfo:
    facts = lane_facts(net_file)
    capacity = []
    for edges in scenario.directions:
        length = sum(f[0] for lane, f in facts.items() if lane.rsplit("_", 1)[0] in edges)
        capacity.append(max(length / (MIN_GAP + VEHICLE_LENGTH), 1.0))
    assert scenario.signal is not None
    return LightInfo(
        tls_id=scenario.signal.tls_id, greens=DIRECTIONS, lanes=DIRECTIONS, out_lanes=(),
        inbound=np.eye(2, dtype=np.int64), outbound=np.zeros((2, 0), np.int64),
        capacity=np.array(capacity), speed_limit=np.ones(2), min_green=float(opts.min_green),
        yellow=0.0,
    )  # fmt: skip


def junction_tick(batch, info: LightInfo, green: int, since: float,
                  count: np.ndarray | None) -> LightTick:  # fmt: skip
    """Row 0 of the junction's TickBatch as its light's tick (`count`: the sensor's, if noisy)."""
    zeros = np.zeros(2, np.int32)
    idle = np.asarray(batch.idle[0, 0])
    return LightTick(
        info=info, time=float(batch.time[0]), green=green, since_switch=since,
        count=np.asarray(batch.count[0, 0]) if count is None else np.asarray(count),
        halting=zeros, queue=zeros, approach=zeros, wait=idle, speed=np.zeros(2),
        bus=np.asarray(batch.bus[0, 0]), heavy=np.asarray(batch.heavy[0, 0]),
        co2=np.asarray(batch.co2[0, 0]), idle=idle, out_queue=np.zeros(0, np.int32),
    )  # fmt: skip


def green_of(phase: int, action_phases: tuple[int, int], last: int) -> int:
    """The action whose SUMO phase is shown; the last green while another phase (a yellow) is."""
    return action_phases.index(phase) if phase in action_phases else last
