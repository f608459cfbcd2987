"""report.md and summary.csv of a sweep (with its figures), from the runs and ticks tables."""

from __future__ import annotations

from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from closedloop.figures import CAPTIONS, write_figures
from closedloop.files import atomic_write
from closedloop.metrics import METRIC_NAMES
from closedloop.stats import paired_comparison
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


def summarise(runs: pd.DataFrame) -> pd.DataFrame:
    """Mean, std and CV of every metric per (scenario, controller), over successful runs."""
    ok = runs[runs["status"] == "ok"]
    metrics = [m for m in (*METRIC_NAMES, *TRIP_METRICS) if m in ok.columns]
    grouped = ok.groupby(["scenario", "controller"])[metrics]
    mean, std = grouped.mean(), grouped.std(ddof=1)
    out = pd.concat({"mean": mean, "std": std, "cv": std / mean.abs().replace(0, np.nan)}, axis=1)
    out.columns = [f"{m}_{stat}" for stat, m in out.columns]
    out["n"] = grouped.size()
    return out.reset_index()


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
    ok = runs[runs["status"] == "ok"]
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
            left = sc[sc.controller == a].set_index("seed")
            right = sc[sc.controller == b].set_index("seed")
            common = left.index.intersection(right.index)
            if len(common) == 0:
                continue
            for m in ("cum_idle", "cum_co2"):
                c = paired_comparison(
                    left.loc[common, m].to_numpy(), right.loc[common, m].to_numpy()
                )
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


def write_report(runs: pd.DataFrame, ticks: pd.DataFrame, out: Path, cfg: Any) -> Path:
    out = Path(out)
    summary = summarise(runs) if len(runs) else pd.DataFrame()
    atomic_write(out / "summary.csv", lambda t: summary.to_csv(t, index=False))
    figures = write_figures(runs, ticks, out) if len(runs) else []
    failed = runs[runs["status"] != "ok"] if len(runs) else runs
    versions = ", ".join(sorted(runs["sumo_version"].astype(str).unique())) if len(runs) else "-"
    parts = [
        f"# Sweep `{cfg.name}`",
        "",
        f"- network: {cfg.network if cfg.net_file is None else cfg.net_file}",
        f"- scenarios: {', '.join(f'S{s}' for s in cfg.scenarios)}; controllers: "
        f"{', '.join(cfg.controllers)}; seeds: {cfg.seeds[0]}-{cfg.seeds[-1]} ({len(cfg.seeds)})",
        f"- SUMO {versions}; runs: {len(runs)}, failed: {len(failed)}",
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
        "## Figures",
        "",
        *[f"![{f}]({f})\n\n{CAPTIONS.get(f, '')}\n" for f in figures],
    ]
    truncated = runs[runs["truncated"].fillna(False).astype(bool)] if "truncated" in runs else []
    if len(truncated):
        parts += ["", f"## Truncated runs (cut at t = {cfg.max_time:.0f} s, network not empty)", ""]
        parts += [f"- S{r.scenario} {r.controller} seed {r.seed}" for r in truncated.itertuples()]
    if len(failed):
        parts += ["", "## Failed runs", ""]
        parts += [
            f"- S{r.scenario} {r.controller} seed {r.seed}: {r.error}" for r in failed.itertuples()
        ]
    path = out / "report.md"
    atomic_write(path, lambda t: Path(t).write_text("\n".join(parts) + "\n"))
    return path
