"""A whole sweep: protocol -> jobs -> runs written as they end -> merged tables, timing, report.

Each finished run is written at once (closedloop.records), keyed by (scenario, controller, seed,
config hash); a rerun skips finished keys and retries failed ones. At the end the per-run files are
merged into runs.parquet, ticks.parquet and summary.csv, and report.md and its figures are written.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax

from closedloop.executors import EXECUTORS, bare_sumo_estimate, parallelism
from closedloop.files import atomic_write
from closedloop.protocol import RESULTS_DIR, SweepConfig
from closedloop.records import Record, RunStore, run_key
from closedloop.setup import Cell, CellKey, cells, fit_missing, plan, resolve, skipped, validate
from sumo_bridge.resources import cache_dir

COMPILE_CACHE = cache_dir("jax")


@dataclass(frozen=True)
class Prepared:
    """A validated sweep: its cells resolved, its run keys, the jobs still to run and where
    results go."""

    cfg: SweepConfig
    out: Path
    cells: dict[CellKey, Cell]
    keys: tuple[str, ...]
    jobs: tuple[Any, ...]

    @property
    def hashes(self) -> dict[CellKey, str]:
        return {k: c.hash for k, c in self.cells.items()}

    @property
    def todo(self) -> int:
        return sum(len(j.seeds) for j in self.jobs)

    def saved(self) -> int:
        """Runs of this sweep finished on disk now."""
        return len(set(self.keys) & RunStore(self.out).done_keys())


def use_compilation_cache(path: Path = COMPILE_CACHE) -> None:
    """Keep compiled decision functions on disk: a rerun (or the next sweep) skips the seconds
    of XLA compilation per controller and batch size."""
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


def prepare(cfg: SweepConfig, out: str | Path | None = None) -> Prepared:
    """Validates everything (configuration errors raise here, before any simulation), fits the
    aif_net models the cache lacks (SUMO), resolves every cell once and plans the runs not yet on
    disk in ``out`` (default results/<protocol name>/)."""
    specs = validate(cfg)
    for name, maps in skipped(cfg).items():
        only = ", ".join(cfg.only_maps[name])
        print(
            f"sweep: {name} runs only on {only} (only_maps); not on {', '.join(maps)}",
            file=sys.stderr,
        )
    fit_missing(specs.values())
    resolved = resolve(specs)
    out = Path(out) if out else RESULTS_DIR / cfg.name
    keys = tuple(
        run_key(n, c, s, resolved[(m, n, c)].hash, m) for m, n, c in cells(cfg) for s in cfg.seeds
    )
    jobs = tuple(plan(cfg, resolved, RunStore(out).done_keys()))
    return Prepared(cfg, out, resolved, keys, jobs)


def run(
    prep: Prepared, executor: str = "local", *, timing: bool = True, report: bool = True
) -> int:
    """Runs the planned jobs, merges the results and writes the report; returns the exit status
    (1 when any run of the sweep failed, else 0)."""
    from tqdm import tqdm

    cfg, out, store = prep.cfg, prep.out, RunStore(prep.out)
    failed = 0
    t0 = time.perf_counter()
    with tqdm(total=prep.todo, unit="run", dynamic_ncols=True, file=sys.stderr) as bar:

        def sink(records: list[Record]) -> None:
            nonlocal failed
            for key, row, ticks in records:
                store.write(key, row, ticks)
                failed += row["status"] != "ok"
                bar.update(1)
            bar.set_postfix(failed=failed)

        EXECUTORS[executor](cfg, prep.jobs, prep.cells, sink)
    wall = time.perf_counter() - t0
    runs = store.load_runs(prep.keys)
    ok = [
        run_key(r.scenario, r.controller, r.seed, r.config_hash, r.map)
        for r in runs.itertuples()
        if r.status == "ok"
    ]
    ticks = store.load_ticks(ok)
    atomic_write(out / "runs.parquet", runs.to_parquet)
    atomic_write(out / "ticks.parquet", ticks.to_parquet)
    stats: dict[str, Any] = {
        "wall_s": wall,
        "runs": prep.todo,
        "workers": cfg.workers,
        "min_ready": cfg.min_ready,
        "parallel": parallelism(cfg),
        "executor": executor,
        "machine": f"{platform.machine()} {os.cpu_count()} cpus {platform.python_version()}",
    }
    if prep.todo and timing:
        scenarios = {(c.spec.map, c.spec.number): c.scenario for c in prep.cells.values()}
        stats["bare_sumo_s"] = bare_sumo_estimate(cfg, scenarios.values(), prep.todo)
        # bare SUMO spread over the cores it can use (workers beyond the cores only help the
        # parent overlap its decisions with stepping)
        stats["ratio"] = wall / (stats["bare_sumo_s"] / stats["parallel"])
    atomic_write(out / "timing.json", json.dumps(stats, indent=1))
    if report:
        from closedloop.report import write_report

        write_report(runs, ticks, out, cfg)
    n_failed = int((runs["status"] != "ok").sum()) if len(runs) else 0
    print(
        f"sweep {cfg.name}: {len(runs)} runs, {n_failed} failed ({failed} this time), "
        f"wall {wall:.1f} s; results in {out}",
        file=sys.stderr,
    )
    if n_failed:
        print(runs.loc[runs.status != "ok", ["scenario", "controller", "seed", "error"]])
    return 1 if n_failed else 0
