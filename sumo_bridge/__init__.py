"""Thin libsumo layer: scenario generation and a supervised worker pool (imports no JAX).

The benchmark floors (bare SUMO, the relay and echo floors) are in sumo_bridge.floors.

Public API:
    load_scenario(name_or_path, disturbances=None) -> Scenario
    build_scenario(scenario, cache_dir=None) -> SumoFiles
    SumoPool(scenario, workers=2, timeout_s=60.0, *, max_ticks=None, max_time=None)
        .start(seeds, *, batch_size=None, initial_phase="scenario", initial_duration=None)
        .tick(phases, min_ready=None) -> TickBatch; .launch(row, seed, ...)
        .result(row) -> RunSummary | RunFailure; .ticks(row) -> {field: (T, ...)}
        .summaries() -> [RunSummary | RunFailure]; .close()
    RowFeeder(pool, seeds, *, with_ticks=False, **light): .first, .turn_over(batch), .finished
    run_batch(scenario, seeds, policy, *, workers=2, min_ready=None, ...) -> [RunResult]
    action_phases(scenario, actions, set_mask=None) -> (B,) SUMO phase codes (-1 = leave)
"""

from sumo_bridge.feeder import RowFeeder, RunResult, run_batch
from sumo_bridge.generate import SumoFiles, build_scenario, sumo_version
from sumo_bridge.pool import SumoPool, action_phases
from sumo_bridge.scenario import Disturbances, Scenario, ScenarioError, load_scenario
from sumo_bridge.types import (
    LEAVE_LIGHT,
    BridgeError,
    RunFailure,
    RunSummary,
    TickBatch,
    TickRecord,
)

__all__ = [
    "LEAVE_LIGHT",
    "BridgeError",
    "Disturbances",
    "RowFeeder",
    "RunFailure",
    "RunResult",
    "RunSummary",
    "Scenario",
    "ScenarioError",
    "SumoFiles",
    "SumoPool",
    "TickBatch",
    "TickRecord",
    "action_phases",
    "build_scenario",
    "load_scenario",
    "run_batch",
    "sumo_version",
]
