"""report.md, summary.csv and figures of a sweep (issue 6), from runs and ticks tables."""

from __future__ import annotations

import tomllib
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from benchmarks.metrics import METRIC_NAMES
from benchmarks.stats import paired_comparison
from benchmarks.store import atomic_write
from benchmarks.sweep_config import REPO_ROOT

PUBLISHED = REPO_ROOT / "configs" / "published_results.toml"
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
ACCIDENT_WINDOW = (2000.0, 2300.0)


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
    with PUBLISHED.open("rb") as f:
        rows = tomllib.load(f)["row"]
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


# -- figures -----------------------------------------------------------------------------------


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save_png(fig, path: Path) -> None:
    atomic_write(path, lambda t: fig.savefig(t, dpi=110, format="png"))
    _plt().close(fig)


def figure_bars(runs: pd.DataFrame, path: Path) -> None:
    plt = _plt()
    ok = runs[runs["status"] == "ok"].copy()
    ok["idle_per_tick"] = ok["cum_idle"] / ok["n_ticks"]
    ok["co2_mmg"] = ok["cum_co2"] / 1e6
    controllers = sorted(ok["controller"].unique())
    scenarios = sorted(ok["scenario"].unique())
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    width = 0.8 / max(len(controllers), 1)
    for ax, col, label in (
        (axes[0], "idle_per_tick", "mean per-tick idle (s)"),
        (axes[1], "co2_mmg", "total CO2 (M mg, sum of sampled rates)"),
    ):
        for i, c in enumerate(controllers):
            g = ok[ok.controller == c].groupby("scenario")[col]
            mean, std = g.mean().reindex(scenarios), g.std(ddof=1).reindex(scenarios)
            x = np.arange(len(scenarios)) + (i - (len(controllers) - 1) / 2) * width
            ax.bar(x, mean, width, yerr=std, capsize=3, label=c)
        ax.set_xticks(np.arange(len(scenarios)), [f"S{s}" for s in scenarios])
        ax.set_ylabel(label)
    axes[0].legend(fontsize=8)
    fig.suptitle("Mean ± 1 std over seeds")
    fig.tight_layout()
    _save_png(fig, path)


def _cumulative(ticks: pd.DataFrame, value: str) -> pd.DataFrame:
    """Per (controller, seed): the cumulative `value` at each decision time."""
    t = ticks.sort_values(["controller", "seed", "time"]).copy()
    t["cum"] = t.groupby(["controller", "seed"])[value].cumsum()
    return t


def figure_cumulative(
    ticks: pd.DataFrame, scenario: int, value: str, ylabel: str, ax, window=None
) -> None:
    sc = ticks[ticks["scenario"] == scenario]
    if sc.empty:
        ax.set_title(f"S{scenario}: no data")
        return
    cum = _cumulative(sc, value)
    for c, g in cum.groupby("controller"):
        stats_ = g.groupby("time")["cum"].agg(["mean", "std"]).fillna(0.0)
        ax.plot(stats_.index, stats_["mean"], label=c)
        ax.fill_between(
            stats_.index, stats_["mean"] - stats_["std"], stats_["mean"] + stats_["std"], alpha=0.2
        )
    if window is not None:
        ax.axvspan(*window, color="red", alpha=0.1, label="accident window")
    ax.set_xlabel("simulation time (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(f"S{scenario}")
    ax.legend(fontsize=8)


def write_figures(runs: pd.DataFrame, ticks: pd.DataFrame, out: Path) -> list[str]:
    plt = _plt()
    names = []
    if (runs.get("status") == "ok").any():
        figure_bars(runs, out / "fig_idle_co2.png")
        names.append("fig_idle_co2.png")
    if ticks.empty:
        return names
    ticks = ticks.copy()
    ticks["idle_total"] = ticks["idle_ns"] + ticks["idle_ew"]
    ticks = ticks.sort_values(["scenario", "controller", "seed", "time"])
    prev = ticks.groupby(["scenario", "controller", "seed"])["phase"].shift()
    ticks["switch"] = (prev.notna() & (ticks["phase"] != prev)).astype(int)
    fig, ax = plt.subplots(figsize=(7, 4))
    figure_cumulative(ticks, 4, "idle_total", "cumulative idle (s)", ax, window=ACCIDENT_WINDOW)
    fig.tight_layout()
    _save_png(fig, out / "fig_s4_cumulative_idle.png")
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, s in zip(axes, (2, 4), strict=True):
        figure_cumulative(ticks, s, "switch", "cumulative switches", ax)
    fig.tight_layout()
    _save_png(fig, out / "fig_cumulative_switches.png")
    return [*names, "fig_s4_cumulative_idle.png", "fig_cumulative_switches.png"]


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
        *[f"![{f}]({f})" for f in figures],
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
