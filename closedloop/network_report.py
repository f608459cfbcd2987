"""report.md, summary.csv and the delay figure of a sweep over network maps (RESCO's metrics).

Per map and scenario: each controller's mean delay, trip time and waiting time with their std and
95 % t-interval over seeds, throughput, switches and decision throughput; paired differences
against max_pressure and against the trained IDQN over common seeds; for the AIF controllers, on
how many of RESCO's real-world maps they beat max_pressure and how far they are from IDQN; and a
figure of mean delay per map and controller with the intervals.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from closedloop.files import atomic_write
from closedloop.stats import paired_comparison

METRICS = ("delay_mean", "trip_time_mean", "waiting_time_mean", "throughput", "switches")
TABLE = ("delay_mean", "trip_time_mean", "waiting_time_mean")
BASELINES = ("max_pressure", "idqn")  # the paired comparisons' references, where they ran
KEY = ["map", "scenario", "controller"]
REAL_MAPS = ("cologne1", "cologne3", "cologne8", "ingolstadt1", "ingolstadt7", "ingolstadt21")
AIF_PREFIX = "aif"  # the active-inference controllers the goal lines are about


def summarise(runs: pd.DataFrame) -> pd.DataFrame:
    """Mean, std, n and the 95 % t-interval half-width of each metric per (map, scenario,
    controller), over successful runs."""
    ok = runs[runs["status"] == "ok"]
    metrics = [m for m in (*METRICS, "cum_idle", "cum_co2") if m in ok.columns]
    grouped = ok.groupby(KEY)[metrics]
    mean, std, n = grouped.mean(), grouped.std(ddof=1), grouped.count()
    half = std / np.sqrt(n) * stats.t.ppf(0.975, (n - 1).clip(lower=1))
    out = pd.concat({"mean": mean, "std": std, "ci95": half.where(n > 1)}, axis=1)
    out.columns = [f"{m}_{stat}" for stat, m in out.columns]
    out["n"] = grouped.size()
    if {"decide_s", "light_decisions"} <= set(ok.columns):
        timing = ok.groupby(KEY)[["decide_s", "light_decisions"]].sum()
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
    for _, r in summary.sort_values(KEY).iterrows():
        lines.append(
            f"| {r['map']} | S{r.scenario} | {r.controller} | {r.n} | "
            + " | ".join(_cell(r, m) for m in TABLE)
            + f" | {r.throughput_mean:.0f} | {r.switches_mean:.0f} |"
            + f" {_rate(r.get('decisions_per_s', np.nan))} |"
        )
    return "\n".join(lines)


def paired_table(runs: pd.DataFrame, baseline: str = BASELINES[0]) -> str:
    ok = runs[runs["status"] == "ok"]
    lines = [
        f"| map | Sc. | controller - {baseline} | seeds | mean delay difference (s) |"
        " 95 % bootstrap CI | Wilcoxon p |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for (m, sc), group in ok.groupby(["map", "scenario"]):
        ref = group[group.controller == baseline].set_index("seed")["delay_mean"]
        for name in sorted(set(group.controller) - {baseline}):
            other = group[group.controller == name].set_index("seed")["delay_mean"]
            common = other.index.intersection(ref.index)
            if not len(common):
                continue
            c = paired_comparison(other[common].to_numpy(), ref[common].to_numpy())
            lines.append(
                f"| {m} | S{sc} | {name} | {c.n} | {c.mean_diff:+.2f} | "
                f"[{c.ci_low:+.2f}, {c.ci_high:+.2f}] | {c.wilcoxon_p:.3g} |"
            )
    return "\n".join(lines) if len(lines) > 2 else f"(no {baseline} runs to compare with)"


def goal_lines(summary: pd.DataFrame) -> list[str]:
    """Per AIF controller and scenario: the real-world maps where its mean delay is below
    max_pressure's, and its mean delay relative to IDQN's where both ran."""
    lines = []
    means = summary.set_index(KEY)["delay_mean_mean"]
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


def figure_delay(summary: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    maps = sorted(summary["map"].unique())
    controllers = sorted(summary["controller"].unique())
    fig, ax = plt.subplots(figsize=(max(6, 1.4 * len(maps)), 4))
    width = 0.8 / max(len(controllers), 1)
    for i, c in enumerate(controllers):
        rows = summary[summary.controller == c].groupby("map")
        mean = rows["delay_mean_mean"].mean().reindex(maps)
        ci = rows["delay_mean_ci95"].mean().reindex(maps).fillna(0.0)
        x = np.arange(len(maps)) + (i - (len(controllers) - 1) / 2) * width
        ax.bar(x, mean, width, yerr=ci, capsize=3, label=c)
    ax.set_xticks(np.arange(len(maps)), maps, rotation=20)
    ax.set_ylabel("mean delay per vehicle (s)")
    ax.set_title("RESCO delay (timeLoss + departDelay), mean and 95 % interval over seeds")
    ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_write(path, lambda t: fig.savefig(t, dpi=110, format="png"))
    plt.close(fig)


def _paired_sections(runs: pd.DataFrame) -> list[str]:
    present = set(runs["controller"]) if len(runs) else set()
    out = []
    for baseline in BASELINES:
        if baseline in present or baseline == BASELINES[0]:
            out += [f"## Paired differences against {baseline} (common seeds)", ""]
            out += [paired_table(runs, baseline) if len(runs) else "(no runs)", ""]
    return out


def write_network_report(runs: pd.DataFrame, out: Path, cfg: Any) -> Path:
    out = Path(out)
    summary = summarise(runs) if len(runs) else pd.DataFrame()
    atomic_write(out / "summary.csv", lambda t: summary.to_csv(t, index=False))
    failed = runs[runs["status"] != "ok"] if len(runs) else runs
    figures = []
    if len(summary):
        figure_delay(summary, out / "fig_delay.png")
        figures.append("fig_delay.png")
    versions = ", ".join(sorted(runs["sumo_version"].astype(str).unique())) if len(runs) else "-"
    maps = ", ".join(sorted(runs["map"].unique())) if len(runs) else "-"
    goal = goal_lines(summary) if len(summary) else []
    parts = [
        f"# Sweep `{cfg.name}`",
        "",
        f"- maps: {maps}",
        f"- scenarios: {', '.join(f'S{s}' for s in cfg.scenarios)} (S0: clean detectors); "
        f"controllers: {', '.join(cfg.controllers)}; seeds: {cfg.seeds[0]}-{cfg.seeds[-1]} "
        f"({len(cfg.seeds)}; SUMO seed = run seed)",
        f"- SUMO {versions}; runs: {len(runs)}, failed: {len(failed)}",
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
        *_paired_sections(runs),
        *(["## Active inference against the baselines", "", *goal] if goal else []),
        "",
        "## Figures",
        "",
        *[f"![{f}]({f})" for f in figures],
    ]
    if len(failed):
        parts += ["", "## Failed runs", ""]
        parts += [
            f"- {r.map} S{r.scenario} {r.controller} seed {r.seed}: {r.error}"
            for r in failed.itertuples()
        ]
    path = out / "report.md"
    atomic_write(path, "\n".join(parts) + "\n")
    return path
