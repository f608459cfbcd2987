"""The sweep's figures: at the junction per-scenario bars of idle and CO2 and cumulative curves per
controller; on network maps the mean delay per map and controller."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from closedloop.files import atomic_write

ACCIDENT_WINDOW = (2000.0, 2300.0)  # SPEC 3: S4's accident, shaded in the cumulative idle figure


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


CARRY_NOTE = (
    "Runs end when the network is empty (their lengths differ); a finished run's last value is "
    "carried forward to the last decision time of the scenario, so the mean does not drop when "
    "the first runs end."
)
CAPTIONS = {
    "fig_idle_co2.png": "Mean per-tick idle and total CO2 per scenario, ± 1 std over seeds.",
    "fig_s4_cumulative_idle.png": "Cumulative idle in S4 (mean ± 1 std over seeds; the accident "
    "window shaded). " + CARRY_NOTE,
    "fig_cumulative_switches.png": "Cumulative switches in S2 and S4 (mean ± 1 std over seeds). "
    + CARRY_NOTE,
}


def cumulative_curves(ticks: pd.DataFrame, value: str) -> pd.DataFrame:
    """Per (controller, time): mean and std over seeds of the cumulative `value`, on the union of
    the decision times of `ticks` (one scenario). A run that has ended holds its last cumulative
    value up to the common end (its total still counts); before its first tick it has none."""
    t = ticks.sort_values(["controller", "seed", "time"]).copy()
    t["cum"] = t.groupby(["controller", "seed"])[value].cumsum()
    times = np.sort(t["time"].unique())
    rows = []
    for c, g in t.groupby("controller"):
        wide = g.pivot(index="time", columns="seed", values="cum").reindex(times).ffill()
        rows.append(
            pd.DataFrame(
                {"controller": c, "time": times, "mean": wide.mean(axis=1).to_numpy(),
                 "std": wide.std(axis=1, ddof=1).fillna(0.0).to_numpy(),
                 "n": wide.notna().sum(axis=1).to_numpy()}
            )
        )  # fmt: skip
    return pd.concat(rows, ignore_index=True)


def figure_cumulative(
    ticks: pd.DataFrame, scenario: int, value: str, ylabel: str, ax, window=None
) -> None:
    sc = ticks[ticks["scenario"] == scenario]
    if sc.empty:
        ax.set_title(f"S{scenario}: no data")
        return
    for c, g in cumulative_curves(sc, value).groupby("controller"):
        ax.plot(g["time"], g["mean"], label=c)
        ax.fill_between(g["time"], g["mean"] - g["std"], g["mean"] + g["std"], alpha=0.2)
    if window is not None:
        ax.axvspan(*window, color="red", alpha=0.1, label="accident window")
    ax.set_xlabel("simulation time (s); ended runs held at their total")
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


def figure_delay(summary: pd.DataFrame, path: Path) -> None:
    """Mean delay per map and controller with the 95 % intervals of a maps summary
    (closedloop.report.summarise_maps)."""
    plt = _plt()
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
    _save_png(fig, path)
