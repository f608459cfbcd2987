"""report.md, summary.csv and the figures of a sweep, from its runs and ticks tables.

One report; its sections are chosen by what the runs contain:

- the paper's junction (runs without a map): SPEC 4's metrics beside the paper's table, paired
  comparisons of idle and CO2 over common seeds, the trip-level truth from SUMO, and the bars and
  cumulative curves of closedloop.figures;
- network maps (RESCO's metrics): per map and scenario each controller's mean delay, trip time and
  waiting time with their std and 95 % t-interval over seeds, throughput, switches and decision
  throughput; paired differences against max_pressure and against the trained IDQN over common
  seeds; for the AIF controllers, on how many of RESCO's real-world maps they beat max_pressure
  and how far they are from IDQN; and a figure of mean delay per map and controller.

Both share the header, the per-group statistics, the paired comparisons (closedloop.stats) and
the lists of truncated and failed runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from closedloop.figures import CAPTIONS, figure_delay, write_figures
from closedloop.files import atomic_write
from closedloop.metrics import METRIC_NAMES
from closedloop.setup import maps_of
from closedloop.stats import PairedComparison, paired_comparison
from sumo_bridge.config import read_toml
from sumo_bridge.resources import config_dir

PUBLISHED = config_dir("published_results.toml")
PAPER_METRICS = ("cum_idle", "cum_co2", "bus_pct", "switches")
TRIP_METRICS = (
    "trip_tripinfo_waiting_time_mean",
    "trip_tripinfo_time_loss_mean",
    "trip_tripinfo_depart_delay_mean",
    "trip_co2_integrated_mg",
    "trip_arrived",
    "trip_pending_max",
    "trip_teleports",
)
# Paired comparisons asked for (first minus second), where both controllers ran.
PAIRS = (
    ("aif_reference", "dqn"),
    ("aif_reference", "rule_based"),
    ("aif", "dqn"),
    ("aif", "rule_based"),
    ("aif", "aif_reference"),
)

MAP_METRICS = ("delay_mean", "trip_time_mean", "waiting_time_mean", "throughput", "switches")
MAP_TABLE = ("delay_mean", "trip_time_mean", "waiting_time_mean")
BASELINES = ("max_pressure", "idqn")  # the paired comparisons' references, where they ran
MAP_KEY = ["map", "scenario", "controller"]
REAL_MAPS = ("cologne1", "cologne3", "cologne8", "ingolstadt1", "ingolstadt7", "ingolstadt21")
AIF_PREFIX = "aif"  # the active-inference controllers the goal lines are about


# ---------------------------------------------------------------------------------------------
# Shared: statistics per group, paired comparisons over common seeds


def _ok(runs: pd.DataFrame) -> pd.DataFrame:
    return runs[runs["status"] == "ok"]


def group_stats(
    runs: pd.DataFrame, key: Sequence[str], metrics: Sequence[str], spread: str
) -> pd.DataFrame:
    """Mean, std and `spread` ("cv": std / |mean|; "ci95": the 95 % t-interval half-width over
    the seeds, none for one seed) of each present metric per `key`, over successful runs; columns
    "<metric>_<stat>" and "n" (runs per group), the groups as columns."""
    ok = _ok(runs)
    grouped = ok.groupby(list(key))[[m for m in metrics if m in ok.columns]]
    mean, std = grouped.mean(), grouped.std(ddof=1)
    if spread == "cv":
        third = std / mean.abs().replace(0, np.nan)
    elif spread == "ci95":
        n = grouped.count()
        third = (std / np.sqrt(n) * stats.t.ppf(0.975, (n - 1).clip(lower=1))).where(n > 1)
    else:
        raise ValueError(f"spread must be 'cv' or 'ci95', got {spread!r}")
    out = pd.concat({"mean": mean, "std": std, spread: third}, axis=1)
    out.columns = [f"{m}_{stat}" for stat, m in out.columns]
    out["n"] = grouped.size()
    return out


def paired_over_seeds(group: pd.DataFrame, a: str, b: str, metric: str) -> PairedComparison | None:
    """`metric` of controller a minus controller b over the seeds both ran in `group` (None when
    they share none)."""
    left = group[group.controller == a].set_index("seed")[metric]
    right = group[group.controller == b].set_index("seed")[metric]
    common = left.index.intersection(right.index)
    if not len(common):
        return None
    return paired_comparison(left[common].to_numpy(), right[common].to_numpy())


# ---------------------------------------------------------------------------------------------
# The paper's junction


def summarise(runs: pd.DataFrame) -> pd.DataFrame:
    """Mean, std and CV of every metric per (scenario, controller), over successful runs."""
    return group_stats(runs, ["scenario", "controller"], (*METRIC_NAMES, *TRIP_METRICS),
                       "cv").reset_index()  # fmt: skip


def published_table() -> pd.DataFrame:
    rows = read_toml(PUBLISHED, "published table")["row"]
    flat = []
    for r in rows:
        d = {"scenario": r["scenario"], "controller": r["controller"]}
        for m in PAPER_METRICS:
            d[f"{m}_mean"], d[f"{m}_std"] = r[m]
        d["cum_co2_mean"] *= 1e6  # the table gives M mg
        d["cum_co2_std"] *= 1e6
        flat.append(d)
    return pd.DataFrame(flat)


def _fmt(m: str, mean: float, std: float) -> str:
    if m == "cum_co2":
        return f"{mean / 1e6:.2f} ± {std / 1e6:.2f}"
    if m == "bus_pct":
        return f"{mean:.2f} ± {std:.2f}"
    return f"{mean:.0f} ± {std:.0f}"


def _diff(m: str, ours: float, paper: float) -> str:
    if m == "bus_pct":
        return f"{ours - paper:+.2f} pt"
    return f"{100.0 * (ours - paper) / paper:+.1f} %"


def paper_comparison(summary: pd.DataFrame) -> str:
    pub = published_table()
    lines = [
        "| Sc. | controller | metric | paper | this run | difference |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    merged = summary.merge(pub, on=["scenario", "controller"], suffixes=("", "_paper"))
    for _, r in merged.sort_values(["scenario", "controller"]).iterrows():
        for m in PAPER_METRICS:
            lines.append(
                f"| {r.scenario} | {r.controller} | {m} | "
                f"{_fmt(m, r[f'{m}_mean_paper'], r[f'{m}_std_paper'])} | "
                f"{_fmt(m, r[f'{m}_mean'], r[f'{m}_std'])} | "
                f"{_diff(m, r[f'{m}_mean'], r[f'{m}_mean_paper'])} |"
            )
    return "\n".join(lines)


def paired_table(runs: pd.DataFrame) -> str:
    """Idle and CO2 of every pair of controllers (PAIRS first) per scenario, over common seeds."""
    ok = _ok(runs)
    present = set(ok["controller"])
    lines = [
        "| Sc. | a - b | metric | seeds | mean difference | 95 % bootstrap CI | Wilcoxon p |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    pairs = [p for p in PAIRS if set(p) <= present]
    pairs += [
        p for p in combinations(sorted(present), 2) if p not in pairs and p[::-1] not in pairs
    ]
    for scenario in sorted(ok["scenario"].unique()):
        sc = ok[ok["scenario"] == scenario]
        for a, b in pairs:
            for m in ("cum_idle", "cum_co2"):
                c = paired_over_seeds(sc, a, b, m)
                if c is None:
                    break
                scale = 1e6 if m == "cum_co2" else 1.0
                unit = " M mg" if m == "cum_co2" else " s"
                lines.append(
                    f"| {scenario} | {a} - {b} | {m} | {c.n} | {c.mean_diff / scale:+.3f}{unit} | "
                    f"[{c.ci_low / scale:+.3f}, {c.ci_high / scale:+.3f}] | {c.wilcoxon_p:.3g} |"
                )
    return "\n".join(lines)


def trip_table(summary: pd.DataFrame) -> str:
    cols = [m for m in TRIP_METRICS if f"{m}_mean" in summary.columns]
    if not cols:
        return "(no trip-level metrics recorded)"
    lines = [
        "| Sc. | controller | " + " | ".join(c.removeprefix("trip_") for c in cols) + " |",
        "| --- | --- | " + " | ".join("---" for _ in cols) + " |",
    ]
    for _, r in summary.sort_values(["scenario", "controller"]).iterrows():
        cells = " | ".join(f"{r[f'{c}_mean']:.4g}" for c in cols)
        lines.append(f"| {r.scenario} | {r.controller} | {cells} |")
    ranking = []
    for scenario, sc in summary.groupby("scenario"):
        by_idle = " < ".join(sc.sort_values("cum_idle_mean")["controller"])
        rank_col = "trip_tripinfo_time_loss_mean_mean"
        by_loss = (
            " < ".join(sc.sort_values(rank_col)["controller"]) if rank_col in sc.columns else "-"
        )
        ranking.append(f"- S{scenario}: by cum_idle {by_idle}; by trip time loss {by_loss}")
    return "\n".join(lines) + "\n\nRanking (lowest first):\n" + "\n".join(ranking)


def _junction_sections(runs: pd.DataFrame, summary: pd.DataFrame, cfg: Any) -> list[str]:
    return [
        f"- network: {cfg.network if cfg.net_file is None else cfg.net_file}",
        f"- scenarios: {', '.join(f'S{s}' for s in cfg.scenarios)}; controllers: "
        f"{', '.join(cfg.controllers)}; seeds: {cfg.seeds[0]}-{cfg.seeds[-1]} ({len(cfg.seeds)})",
        _runs_line(runs),
        "",
        "Metrics are SPEC 4's paper-compatible ones (sampled every 10 s; CO2 a sum of sampled "
        "rates); the trip-level truth from SUMO follows below. In the paper's table, AIF is the "
        "reference-compatible `aif_reference` controller.",
        "",
        "## The paper's table beside this run",
        "",
        paper_comparison(summary) if len(summary) else "(no successful runs)",
        "",
        "## Paired comparisons over common seeds",
        "",
        paired_table(runs) if len(runs) else "(no runs)",
        "",
        "## Trip-level metrics (means over seeds)",
        "",
        trip_table(summary) if len(summary) else "(no runs)",
        "",
    ]


# ---------------------------------------------------------------------------------------------
# Network maps


def summarise_maps(runs: pd.DataFrame) -> pd.DataFrame:
    """Mean, std, n and the 95 % t-interval half-width of each metric per (map, scenario,
    controller), over successful runs, and the decisions per second of the jitted calls."""
    out = group_stats(runs, MAP_KEY, (*MAP_METRICS, "cum_idle", "cum_co2"), "ci95")
    ok = _ok(runs)
    if {"decide_s", "light_decisions"} <= set(ok.columns):
        timing = ok.groupby(MAP_KEY)[["decide_s", "light_decisions"]].sum()
        rate = timing["light_decisions"] / timing["decide_s"]
        out["decisions_per_s"] = rate.where(timing["decide_s"] > 0)
    return out.reset_index()


def _rate(value: float) -> str:
    return "-" if pd.isna(value) else f"{value:,.0f}"


def _cell(r: pd.Series, m: str) -> str:
    ci = r[f"{m}_ci95"]
    ci = "" if pd.isna(ci) else f" [±{ci:.1f}]"
    return f"{r[f'{m}_mean']:.1f} ± {r[f'{m}_std']:.1f}{ci}"


def map_table(summary: pd.DataFrame) -> str:
    lines = [
        "| map | Sc. | controller | seeds | delay (s) | trip time (s) | waiting (s) | throughput |"
        " switches | decisions/s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for _, r in summary.sort_values(MAP_KEY).iterrows():
        lines.append(
            f"| {r['map']} | S{r.scenario} | {r.controller} | {r.n} | "
            + " | ".join(_cell(r, m) for m in MAP_TABLE)
            + f" | {r.throughput_mean:.0f} | {r.switches_mean:.0f} |"
            + f" {_rate(r.get('decisions_per_s', np.nan))} |"
        )
    return "\n".join(lines)


def paired_against(runs: pd.DataFrame, baseline: str = BASELINES[0]) -> str:
    """Mean delay of every controller minus `baseline`'s per map and scenario, common seeds."""
    ok = _ok(runs)
    lines = [
        f"| map | Sc. | controller - {baseline} | seeds | mean delay difference (s) |"
        " 95 % bootstrap CI | Wilcoxon p |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for (m, sc), group in ok.groupby(["map", "scenario"]):
        for name in sorted(set(group.controller) - {baseline}):
            c = paired_over_seeds(group, name, baseline, "delay_mean")
            if c is None:
                continue
            lines.append(
                f"| {m} | S{sc} | {name} | {c.n} | {c.mean_diff:+.2f} | "
                f"[{c.ci_low:+.2f}, {c.ci_high:+.2f}] | {c.wilcoxon_p:.3g} |"
            )
    return "\n".join(lines) if len(lines) > 2 else f"(no {baseline} runs to compare with)"


def goal_lines(summary: pd.DataFrame) -> list[str]:
    """Per AIF controller and scenario: the real-world maps where its mean delay is below
    max_pressure's, and its mean delay relative to IDQN's where both ran."""
    lines = []
    means = summary.set_index(MAP_KEY)["delay_mean_mean"]
    for (sc, name), group in summary.groupby(["scenario", "controller"]):
        if not name.startswith(AIF_PREFIX):
            continue
        beat, real, vs_idqn = [], [], []
        for m in group["map"]:
            mine = means[(m, sc, name)]
            mp = means.get((m, sc, "max_pressure"))
            if m in REAL_MAPS and mp is not None:
                real.append(m)
                if mine < mp:
                    beat.append(m)
            idqn = means.get((m, sc, "idqn"))
            if idqn is not None:
                vs_idqn.append(f"{m} {100 * (mine / idqn - 1):+.1f} %")
        if real:
            lines.append(
                f"- S{sc} {name}: below max_pressure's mean delay on {len(beat)} of {len(real)} "
                f"real-world maps ({', '.join(beat) or 'none'})"
            )
        if vs_idqn:
            lines.append(f"- S{sc} {name} against idqn's mean delay: {'; '.join(vs_idqn)}")
    return lines


def _map_sections(runs: pd.DataFrame, summary: pd.DataFrame, cfg: Any) -> list[str]:
    present = set(runs["controller"]) if len(runs) else set()
    paired = []
    for baseline in BASELINES:
        if baseline in present or baseline == BASELINES[0]:
            paired += [f"## Paired differences against {baseline} (common seeds)", ""]
            paired += [paired_against(runs, baseline) if len(runs) else "(no runs)", ""]
    goal = goal_lines(summary) if len(summary) else []
    maps = ", ".join(sorted(runs["map"].unique())) if len(runs) else "-"
    return [
        f"- maps: {maps}",
        f"- scenarios: {', '.join(f'S{s}' for s in cfg.scenarios)} (S0: clean detectors); "
        f"controllers: {', '.join(cfg.controllers)}; seeds: {cfg.seeds[0]}-{cfg.seeds[-1]} "
        f"({len(cfg.seeds)}; SUMO seed = run seed)",
        _runs_line(runs),
        "",
        "Delay is RESCO's: per vehicle timeLoss + departDelay over the tripinfo (unfinished "
        "vehicles included), plus, for `<vehicle>` route entries scheduled after the last "
        "insertion, the time from their scheduled depart to the end (RESCO's rule; on `<trip>` "
        "maps that set is empty, as in RESCO). Trip time and waiting are tripinfo means. Cells: "
        "mean ± std over seeds [± 95 % t-interval half-width]. Decisions/s: light-decisions per "
        "second of the jitted decision calls (each run's share of its batched calls; the first "
        "call of each batch size, mostly compilation, excluded).",
        "",
        "## Per map",
        "",
        map_table(summary) if len(summary) else "(no successful runs)",
        "",
        *paired,
        *(["## Active inference against the baselines", "", *goal] if goal else []),
        "",
    ]


# ---------------------------------------------------------------------------------------------
# The report


def on_maps(runs: pd.DataFrame, cfg: Any) -> bool:
    """Whether the runs are on network maps (else the junction's); without runs, the protocol's."""
    if len(runs) and "map" in runs.columns:
        return bool((runs["map"].astype(str) != "").any())
    return maps_of(cfg) != ("",)


def _runs_line(runs: pd.DataFrame) -> str:
    versions = ", ".join(sorted(runs["sumo_version"].astype(str).unique())) if len(runs) else "-"
    failed = (runs["status"] != "ok").sum() if len(runs) else 0
    return f"- SUMO {versions}; runs: {len(runs)}, failed: {failed}"


def _run_name(r: Any, maps: bool) -> str:
    return f"{r.map + ' ' if maps else ''}S{r.scenario} {r.controller} seed {r.seed}"


def write_report(runs: pd.DataFrame, ticks: pd.DataFrame, out: Path, cfg: Any) -> Path:
    """report.md, summary.csv and the figures in `out`; returns report.md's path."""
    out = Path(out)
    maps = on_maps(runs, cfg)
    summary = pd.DataFrame()
    if len(runs):
        summary = summarise_maps(runs) if maps else summarise(runs)
    atomic_write(out / "summary.csv", lambda t: summary.to_csv(t, index=False))
    figures: list[str] = []
    if maps and len(summary):
        figure_delay(summary, out / "fig_delay.png")
        figures.append("fig_delay.png")
    elif not maps and len(runs):
        figures = write_figures(runs, ticks, out)
    sections = _map_sections if maps else _junction_sections
    parts = [
        f"# Sweep `{cfg.name}`",
        "",
        *sections(runs, summary, cfg),
        "## Figures",
        "",
        *[f"![{f}]({f})" + (f"\n\n{CAPTIONS[f]}\n" if f in CAPTIONS else "") for f in figures],
    ]
    truncated = runs[runs["truncated"].fillna(False).astype(bool)] if "truncated" in runs else []
    if not maps and len(truncated):
        parts += ["", f"## Truncated runs (cut at t = {cfg.max_time:.0f} s, network not empty)", ""]
        parts += [f"- {_run_name(r, maps)}" for r in truncated.itertuples()]
    failed = runs[runs["status"] != "ok"] if len(runs) else runs
    if len(failed):
        parts += ["", "## Failed runs", ""]
        parts += [f"- {_run_name(r, maps)}: {r.error}" for r in failed.itertuples()]
    path = out / "report.md"
    atomic_write(path, "\n".join(parts) + "\n")
    return path
