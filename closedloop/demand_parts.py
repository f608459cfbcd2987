"""Which part of a generated day makes `rule_based` differ on it: each part swapped for the
published file's alone (sumo_bridge.splice), run paired by seed (the same SUMO and sensor seeds).

A variant is a route file on the generated network; its runs go through the sweep (one output
folder per variant under ``out``, so an interrupted experiment resumes). Effects are paired
differences of a metric against the published file's runs of the same seeds.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import msgspec
import pandas as pd

from closedloop import sweep
from closedloop.protocol import SweepConfig
from closedloop.stats import paired_comparison
from sumo_bridge.generate import build_scenario, route_xml
from sumo_bridge.scenario import Scenario
from sumo_bridge.splice import part_of, splice

PUBLISHED = "published"


@dataclass(frozen=True)
class Variant:
    name: str  # e.g. "day3+buses": day 3 with the published buses
    route_file: Path


def day_scenario(scenario: Scenario, demand_seed: int) -> Scenario:
    """The scenario with another demand seed (another draw of the heavy vehicles)."""
    assert scenario.demand is not None
    return msgspec.structs.replace(
        scenario, demand=msgspec.structs.replace(scenario.demand, seed=demand_seed)
    )


def variants(
    scenario: Scenario, published: Path, days: list[int], parts: list[str], out: Path
) -> list[Variant]:
    """The published file, each generated day, and each day with each part published."""
    out.mkdir(parents=True, exist_ok=True)
    found = [Variant(PUBLISHED, published)]
    for d in days:
        day = out / f"day{d}.rou.xml"
        day.write_text(route_xml(day_scenario(scenario, d)))
        found.append(Variant(f"day{d}", day))
        for p in parts:
            path = out / f"day{d}+{p}.rou.xml"
            path.write_text(splice(day, published, part_of(p)))
            found.append(Variant(f"day{d}+{p}", path))
    return found


def run_variant(
    cfg: SweepConfig, net_file: str, variant: Variant, out: Path, seeds: tuple[int, ...]
) -> pd.DataFrame:
    """The variant's runs (its own folder under ``out``; finished runs are kept)."""
    vcfg = cfg.replace(
        name=variant.name, net_file=net_file, route_file=str(variant.route_file), seeds=seeds
    )
    prep = sweep.prepare(vcfg, out / variant.name)
    sweep.run(prep, timing=False, report=False)
    runs = pd.read_parquet(out / variant.name / "runs.parquet")
    return runs.assign(variant=variant.name)


def effects(runs: pd.DataFrame, metric: str = "cum_idle") -> pd.DataFrame:
    """Per variant, scenario and controller: mean, and the paired difference against the
    published file's runs (mean, 95 % bootstrap interval, relative to the published mean)."""
    ok = runs[runs.status == "ok"]
    rows = []
    for (sc, ctrl), group in ok.groupby(["scenario", "controller"]):
        table = group.pivot_table(index="seed", columns="variant", values=metric)
        if PUBLISHED not in table:
            raise ValueError(f"S{sc} {ctrl}: no runs of the published file")
        for v in table.columns:
            both = pd.DataFrame({"a": table[v], "b": table[PUBLISHED]}).dropna()
            c = paired_comparison(both.a.to_numpy(), both.b.to_numpy())
            ref = float(both.b.mean())
            rows.append({
                "scenario": sc, "controller": ctrl, "variant": v, "n": c.n,
                "mean": float(table[v].mean()), "diff": c.mean_diff,
                "pct": 100 * c.mean_diff / ref, "pct_low": 100 * c.ci_low / ref,
                "pct_high": 100 * c.ci_high / ref,
            })  # fmt: skip
    return pd.DataFrame(rows)


def net_file(scenario: Scenario) -> str:
    """The generated network's file (built and cached)."""
    return build_scenario(scenario).net_file
