"""Thin libsumo layer: scenario generation and a supervised worker pool (imports no JAX).

The benchmark floors (bare SUMO, the relay and echo floors) are in sumo_bridge.floors.

Public API:
    load_scenario(name_or_path, disturbances=None) -> Scenario   ("paper", "resco/cologne8", ...)
    ConfigError: a malformed config, "file: field: what" (ScenarioError: its old name)
    user_network(net_file, route_files, signals_file=None) -> Scenario (a network scenario)
    signal_plans(scenario) -> (L,) LightPlan of a network scenario's controlled lights
    build_scenario(scenario, cache_dir=None) -> SumoFiles
    SumoPool(scenario, workers=2, timeout_s=60.0, *, max_ticks=None, max_time=None)
        .start(seeds, *, batch_size=None, initial_phase="scenario", initial_duration=None)
        .start(seeds, *, batch_size=None, detection_m=200.0, light_policy="every_tick")  (network)
        .tick(actions (B, L), min_ready=None) -> TickBatch; .launch(row, seed, ...)
        .layout (the batch's L, N, K); .plans (a network's lights, None for the junction)
        .result(row) -> RunSummary | RunFailure; .ticks(row) -> {field: (T, ...)}
        .summaries() -> [RunSummary | RunFailure]; .close()
    RowFeeder(pool, seeds, *, with_ticks=False, **light): .first, .turn_over(batch), .finished
    run_batch(scenario, seeds, policy, *, workers=2, min_ready=None, ...) -> [RunResult]
    action_phases(scenario, actions, set_mask=None) -> (B, 1) the junction's SUMO phase codes
"""

from sumo_bridge.extra import require_extra

require_extra("sumo_bridge", ("libsumo", "sumolib", "msgspec"))

from sumo_bridge.config import ConfigError
from sumo_bridge.feeder import RowFeeder, RunResult, run_batch
from sumo_bridge.generate import SumoFiles, build_scenario, sumo_version
from sumo_bridge.netscenario import signal_plans, user_network
from sumo_bridge.pool import SumoPool, action_phases
from sumo_bridge.scenario import Disturbances, Scenario, ScenarioError, Signals, load_scenario
from sumo_bridge.signals import LightPlan
from sumo_bridge.types import (
    LEAVE_LIGHT,
    BridgeError,
    RunFailure,
    RunSummary,
    TickBatch,
)

__all__ = [
    "LEAVE_LIGHT",
    "BridgeError",
    "ConfigError",
    "Disturbances",
    "LightPlan",
    "RowFeeder",
    "RunFailure",
    "RunResult",
    "RunSummary",
    "Scenario",
    "ScenarioError",
    "Signals",
    "SumoFiles",
    "SumoPool",
    "TickBatch",
    "action_phases",
    "build_scenario",
    "load_scenario",
    "run_batch",
    "signal_plans",
    "sumo_version",
    "user_network",
]
