"""Running a sweep's jobs: locally in one worker pool, or as Ray tasks.

Both hand each finished run's records to ``sink`` as soon as it ends, so the caller writes it at
once; an interrupted sweep loses only the runs in flight. Every function a Ray task runs lives in
an importable module (never ``__main__``), so the tasks unpickle in Ray's workers.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence

import jax
import numpy as np

from closedloop.driver import sensor_for, stream_runs
from closedloop.protocol import SweepConfig
from closedloop.records import Record, run_records
from closedloop.setup import Cell, CellKey, Job, resolve_cell
from sumo_bridge import Scenario, SumoPool

Sink = Callable[[list[Record]], None]


def iter_job(cfg: SweepConfig, cell: Cell, job: Job, pool: SumoPool) -> Iterator[list[Record]]:
    """Runs one job's seeds of ``cell`` through ``pool`` (pool.workers rows, refilled as runs
    end) and yields each run's records as soon as it is finished."""
    # The sensor's draws and the AIF decisions are defined in float64 (SPEC 3, 6.2).
    jax.config.update("jax_enable_x64", True)
    ready = min(cfg.min_ready, pool.workers) or None
    runs = stream_runs(
        pool, cell.controller, cell.params, job.seeds, sensor_for(pool.scenario), min_ready=ready
    )
    for out in runs:
        yield run_records(
            job.scenario, job.controller, cell.hash, cell.network, [out], job.map,
            pool.scenario.demand,
        )  # fmt: skip


def run_job(cfg: SweepConfig, job: Job) -> list[Record]:
    """One job in a fresh pool of cfg.workers workers (a Ray task: its cell resolved here, the
    parent having validated the sweep and fitted its models); returns all its records."""
    jax.config.update("jax_enable_x64", True)  # before the controller is built (SPEC 6.2)
    cell = resolve_cell(cfg, job.cell)
    with SumoPool(cell.scenario, workers=cfg.workers, max_time=cfg.max_time) as pool:
        return [rec for batch in iter_job(cfg, cell, job, pool) for rec in batch]


def merged(jobs: Sequence[Job]) -> list[Job]:
    """Consecutive chunks of one cell as one job: one stream fills every row."""
    out: list[Job] = []
    for job in jobs:
        if out and out[-1].cell == job.cell:
            out[-1] = Job(job.scenario, job.controller, out[-1].seeds + job.seeds, job.map)
        else:
            out.append(job)
    return out


def execute_local(
    cfg: SweepConfig, jobs: Sequence[Job], cells: Mapping[CellKey, Cell], sink: Sink,
    **pool_options,
) -> None:  # fmt: skip
    """Every job in one pool of cfg.workers workers (its scenario switched between jobs);
    ``pool_options``: further `SumoPool` options (e.g. per_second)."""
    pool: SumoPool | None = None
    where: tuple[str, int] | None = None
    try:
        for job in merged(jobs):
            cell = cells[job.cell]
            if pool is None:
                pool = SumoPool(cell.scenario, cfg.workers, max_time=cfg.max_time, **pool_options)
            elif (job.map, job.scenario) != where:
                pool.set_scenario(cell.scenario)
            where = (job.map, job.scenario)
            for records in iter_job(cfg, cell, job, pool):
                sink(records)
    finally:
        if pool is not None:
            pool.close()


def execute_ray(
    cfg: SweepConfig, jobs: Sequence[Job], cells: Mapping[CellKey, Cell], sink: Sink
) -> None:
    """Each job a Ray task running the same driver in a pool of one SUMO worker; Ray spreads the
    tasks over the cluster's CPUs. Uses the cluster the caller connected to (`ray.init(address)`),
    else starts a local one with one CPU per simulation that can step at once."""
    import ray

    own = not ray.is_initialized()
    if own:
        ray.init(num_cpus=parallelism(cfg), include_dashboard=False, log_to_driver=False)
    try:
        task_cfg = cfg.replace(workers=1, min_ready=0)
        remote = ray.remote(num_cpus=1, max_retries=0)(run_job)
        pending = [remote.remote(task_cfg, job) for job in jobs]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                sink(ray.get(ref))
    finally:
        if own:
            ray.shutdown()


EXECUTORS = {"local": execute_local, "ray": execute_ray}


def parallelism(cfg: SweepConfig) -> int:
    """Simulations that can step at once: the workers, at most one per core."""
    return max(1, min(cfg.workers, os.cpu_count() or 1))


def bare_sumo_estimate(
    cfg: SweepConfig, scenarios: Iterable[Scenario], runs: int, per_worker: int = 2
) -> float:
    """Bare SUMO seconds for ``runs`` runs (one core each): a sample per scenario (one per map and
    disturbance set), timed, scaled.

    Same method as benchmarks.bridge_overhead: the static program, no measurement, the same
    outputs, in P = parallelism(cfg) spawned workers, ``per_worker`` seeds each; the per-run time
    is the sample's wall time times P over its size.
    """
    from sumo_bridge.floors import bare_runs

    p = parallelism(cfg)
    per_run = []
    for scenario in scenarios:
        with SumoPool(scenario, workers=p) as pool:
            seeds = list(cfg.seeds[: p * per_worker])
            bare_runs(pool, seeds[:p])  # warm start: files cached, every worker up
            t0 = time.perf_counter()
            bare_runs(pool, seeds)
            wall = time.perf_counter() - t0
        per_run.append(wall * min(p, len(seeds)) / len(seeds))
    return float(np.mean(per_run)) * runs
