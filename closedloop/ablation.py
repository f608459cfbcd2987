"""Which of the published code's departures from the paper matter (SPEC 8): one setting at a time.

A study is a list of `Variant`s: a base AIF controller (``aif_reference`` or ``aif``) with some
constructor options changed, or run in a scenario with S1's sensor noise off. Each variant is
registered under a name that spells its options (``aif_reference[weights=own]``), so its runs are
keyed, stored and resumed by the sweep machinery (closedloop.sweep: the same pool, records and
config hashes); the variants that need another scenario run as a second sweep in their own
folder. The effect of a variant is the paired difference variant - base over common seeds per
scenario and metric (closedloop.stats: 95 % bootstrap interval, Wilcoxon p).

Studies: "differences" (from aif_reference toward the paper, one difference at a time, and from
aif toward the published code) and "gridlock" (aif settings that follow the paper's equations,
against the paper-faithful defaults).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
import tomli_w

from closedloop import sweep
from closedloop.executors import EXECUTORS
from closedloop.files import atomic_write
from closedloop.protocol import SweepConfig, load_sweep, resolve_path
from closedloop.records import RunStore
from closedloop.setup import SCENARIO_DIR
from closedloop.stats import paired_comparison
from sumo_bridge import load_scenario
from sumo_bridge.config import read_toml
from traffic_control import registry

# metric column -> (label, scale of the table's unit)
METRICS = {
    "cum_idle": ("idle (s)", 1.0),
    "cum_co2": ("CO2 (M mg)", 1e-6),
    "switches": ("switches", 1.0),
    "trip_delay": ("trip delay (s)", 1.0),
    "truncated": ("cut at max_time (share)", 1.0),
}
COLUMNS = ("difference", "direction", "scenario", "metric", "mean_diff", "ci_low", "ci_high",
           "p_value", "n", "base_mean", "variant_mean")  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Variant:
    """A base controller with ``options`` changed (constructor keywords over its model-file
    settings), or with S1's sensor noise ``noise`` (None: the scenario's own)."""

    difference: str  # what changes ("baseline" for the base itself)
    direction: str  # e.g. "aif_reference -> paper"
    base: str  # "aif_reference" or "aif"
    options: tuple[tuple[str, Any], ...] = ()
    noise: bool | None = None
    per_second: bool = False  # the same runs, idle and CO2 sampled every 1 s (SPEC 8)
    against: str | None = None  # the controller it is compared with (None: its base)

    @property
    def reference(self) -> str:
        return self.against or self.base

    @property
    def name(self) -> str:
        """The registered controller name: the base and its options."""
        opts = ",".join(f"{k}={v}" for k, v in self.options)
        return f"{self.base}[{opts}]" if opts else self.base

    @property
    def scenario_key(self) -> str:
        if self.per_second:
            return "per_second"
        return "default" if self.noise is None else f"noise_{'on' if self.noise else 'off'}"


def _v(difference: str, direction: str, base: str, **options: Any) -> Variant:
    return Variant(difference, direction, base, tuple(sorted(options.items())))


# aif's settings that the gridlock fix changed, pinned in the studies' variant names so that a
# study means the same whatever the model file's defaults are (configs/models/paper.toml)
AIF_NOW = (("lagged", False), ("loads", "expected"))
AIF_OLD = (("lagged", True), ("loads", "expected"))


def _aif(difference: str, direction: str, pins, against: str | None, **kw: Any) -> Variant:
    """An aif variant: ``pins`` with the options in ``kw`` over them (noise, per_second apart)."""
    noise, per_second = kw.pop("noise", None), kw.pop("per_second", False)
    opts = tuple(sorted({**dict(pins), **kw}.items()))
    return Variant(difference, direction, "aif", opts, noise, per_second, against)


def differences_study() -> list[Variant]:
    """From aif_reference toward the paper, then from aif toward the published code (SPEC 8).

    The carried prior only matters with the KL, so from aif it comes with the KL. The noise and
    per-second variants change the scenario and the metric, not the controller: both go toward
    the paper from either base."""
    to_paper, to_code, ref = "aif_reference -> paper", "aif -> code", "aif_reference"
    base = Variant("baseline", "baseline", "aif", AIF_NOW)

    def code(difference: str, **kw: Any) -> Variant:
        return _aif(difference, to_code, AIF_NOW, base.name, **kw)

    return [
        _v("crossed weights", to_paper, ref, weights="own"),
        _v("EV: KL to prior -> information gain", to_paper, ref, ev="info_gain"),
        _v("per-decision renormalisation", to_paper, ref, rescale=False),
        _v("lagged greedy choice", to_paper, ref, lagged=False),
        _v("1e-300 guards", to_paper, ref, guards=False),
        _v("carried prior in the KL", to_paper, ref, carried_prior=False),
        Variant("noise on in S1", to_paper, ref, noise=False),
        Variant("metrics every 10 s -> every 1 s", to_paper, ref, per_second=True),
        base,
        code("crossed weights", weights="crossed"),
        code("EV: information gain -> KL to carried prior", ev="kl_prior", carried_prior=True),
        code("per-decision renormalisation", rescale=True),
        code("lagged greedy choice", lagged=True),
        code("1e-300 guards", guards=True),
        _aif("noise on in S1", "aif -> paper", AIF_NOW, base.name, noise=False),
        _aif(
            "metrics every 10 s -> every 1 s", "aif -> paper", AIF_NOW, base.name, per_second=True
        ),
    ]


def gridlock_study() -> list[Variant]:
    """aif settings within the paper's equations, each against aif's old defaults (the published
    lagged continuation with SPEC 6.3's expected-count load shares: the setting that gridlocks)."""
    fix = "aif (old defaults) -> fix"
    old = Variant("baseline", "baseline", "aif", AIF_OLD)

    def v(difference: str, **kw: Any) -> Variant:
        return _aif(difference, fix, AIF_OLD, old.name, **kw)

    return [
        old,
        v("horizon 1", horizon=1),
        v("horizon 10", horizon=10),
        v("gamma 0.5", gamma=0.5),
        v("gamma 0.9", gamma=0.9),
        v("depth 3", depth=3),
        v("switch cost 0.3", switch_cost=0.3),
        v("observed load shares", loads="observed"),
        v("greedy at the current belief (the new default)", lagged=False),
        v("both", lagged=False, loads="observed"),
    ]


STUDIES = {"differences": differences_study, "gridlock": gridlock_study}


def _with_baselines(variants: Sequence[Variant]) -> list[Variant]:
    """The variants and, for each base and scenario they use, the base itself."""
    out = list(variants)
    for v in variants:
        base = Variant("baseline", "baseline", v.base)  # always in the default scenario
        if v.against is None and v.difference != "baseline" and base not in out:
            out.append(base)
    return out


def register_variants(variants: Sequence[Variant]) -> None:
    """Registers each variant's name as a controller: its base's registration with the options
    over the model file's settings (the options are in the name, so in the run keys)."""
    for v in variants:
        if v.name == v.base:
            continue
        base = registry.registration(v.base)
        extra = dict(v.options)

        def options(spec, _base=base, _extra=extra):
            return {**(_base.model_options(spec) if _base.model_options else {}), **_extra}

        registry.register(dataclasses.replace(base, name=v.name, model_options=options))


def scenario_file(out: Path, noise: bool | None, source: Path | None = None) -> Path:
    """The paper scenario as a file in ``out`` (a snapshot, reused on resume, so a study's runs
    share one scenario), with [disturbances] noise set when ``noise`` is not None."""
    key = "default" if noise is None else f"noise_{'on' if noise else 'off'}"
    path = out / f"scenario_{key}.toml"
    if path.is_file():
        return path
    table = read_toml(source or SCENARIO_DIR / "paper.toml", "scenario")
    if noise is not None:
        table.setdefault("disturbances", {})["noise"] = noise
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda t: Path(t).write_text(tomli_w.dumps(table)))
    return path


class Plan(NamedTuple):
    """One sweep of a study: its prepared runs, its variants and the executor that runs it."""

    prep: sweep.Prepared
    variants: list[Variant]
    executor: str = "local"


PER_SECOND = "local_per_second"  # the local executor whose pool samples idle and CO2 every 1 s
EXECUTORS.setdefault(PER_SECOND, functools.partial(EXECUTORS["local"], per_second=True))


def model_file(out: Path, source: Path | None = None) -> Path:
    """The model file as a snapshot in ``out`` (reused on resume): a study's runs and keys do not
    change when configs/models/paper.toml does."""
    path = out / "model.toml"
    if not path.is_file():
        text = (source or resolve_path(load_sweep("quick").model)).read_bytes()
        atomic_write(path, text)
    return path


def plan_sweeps(
    variants: Sequence[Variant],
    out: Path,
    seeds: Sequence[int],
    scenarios: Sequence[int],
    base_cfg: SweepConfig | None = None,
) -> list[Plan]:
    """One prepared sweep per scenario file or sampling (its own folder under ``out``) and its
    variants. Noise variants run S1 only (the paper's S1 has no noise; S2-S4 keep it in both)."""
    base_cfg = base_cfg or load_sweep("quick")
    variants = _with_baselines(variants)
    register_variants(variants)
    groups: dict[str, list[Variant]] = {}
    for v in variants:
        groups.setdefault(v.scenario_key, []).append(v)
    plans = []
    for key, group in groups.items():
        noise = group[0].noise
        numbers = tuple(scenarios) if noise is None else tuple(s for s in scenarios if s == 1)
        if not numbers:
            continue
        cfg = base_cfg.replace(
            name=f"ablation_{key}",
            network=str(scenario_file(out, noise)),
            model=str(model_file(out)),
            scenarios=numbers,
            controllers=tuple(dict.fromkeys(v.name for v in group)),
            seeds=tuple(seeds),
        )
        executor = PER_SECOND if group[0].per_second else "local"
        plans.append(Plan(sweep.prepare(cfg, out / key), group, executor))
    return plans


def _runs(plan: Plan) -> pd.DataFrame:
    """A plan's finished runs, with trip delay; per-second runs report their per-second sums
    (t <= 3,600 s) divided by the samples per decision interval, in the per-tick metrics' units."""
    runs = RunStore(plan.prep.out).load_runs(plan.prep.keys)
    if not len(runs):
        return runs
    runs = runs[runs.status == "ok"].copy()
    trips = runs["trip_trips"].where(runs["trip_trips"] > 0)
    runs["trip_delay"] = (
        runs["trip_tripinfo_time_loss_sum"] + runs["trip_tripinfo_depart_delay_sum"]
    ) / trips
    runs["truncated"] = runs["truncated"].astype(float)
    if plan.variants[0].per_second:
        interval = float(load_scenario(plan.prep.cfg.network).simulation.decision_interval)
        runs["cum_idle"] = runs["trip_idle_1s_3600"] / interval
        runs["cum_co2"] = runs["trip_co2_1s_3600"] / interval
    return runs


def all_effects(plans: Sequence[Plan]) -> pd.DataFrame:
    """Every variant's effect: option variants against their base in the same sweep; noise and
    per-second variants against the base in the default sweep."""
    by_key = {p.variants[0].scenario_key: _runs(p) for p in plans}
    default = by_key.get("default", pd.DataFrame())
    frames = []
    for plan in plans:
        runs = by_key[plan.variants[0].scenario_key]
        own = plan.variants[0].scenario_key == "default"
        if not len(runs) or not (own or len(default)):
            continue
        for v in plan.variants:
            if v.difference == "baseline":
                continue
            base_runs = runs if own else default
            for scenario in sorted(runs.scenario.unique()):
                a = runs[(runs.controller == v.name) & (runs.scenario == scenario)]
                b = base_runs[
                    (base_runs.controller == v.reference) & (base_runs.scenario == scenario)
                ]
                frames.append(pd.DataFrame(_compare(v, scenario, a, b), columns=list(COLUMNS)))
    frames = [f for f in frames if len(f)]
    if not frames:
        return pd.DataFrame(columns=list(COLUMNS))
    return pd.concat(frames, ignore_index=True)


def _compare(v: Variant, scenario: int, a: pd.DataFrame, b: pd.DataFrame) -> list[dict]:
    a, b = a.set_index("seed"), b.set_index("seed")
    common = sorted(set(a.index) & set(b.index))
    rows = []
    if not common:
        return rows
    for metric in METRICS:
        x = a.loc[common, metric].to_numpy(float)
        y = b.loc[common, metric].to_numpy(float)
        c = paired_comparison(x, y)
        rows.append(
            dict(
                difference=v.difference, direction=v.direction, scenario=int(scenario),
                metric=metric, mean_diff=c.mean_diff, ci_low=c.ci_low, ci_high=c.ci_high,
                p_value=c.wilcoxon_p, n=c.n, base_mean=float(np.mean(y)),
                variant_mean=float(np.mean(x)),
            )
        )  # fmt: skip
    return rows


def _cell(row: pd.Series, scale: float) -> str:
    star = "*" if np.isfinite(row.p_value) and row.p_value < 0.05 else ""
    m, lo, hi = (row[k] * scale for k in ("mean_diff", "ci_low", "ci_high"))
    digits = 2 if scale < 1 or abs(m) < 10 else 0
    return f"{m:+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]{star}"


def markdown(table: pd.DataFrame, seeds: Sequence[int], title: str) -> str:
    """ablation.md: per direction, one row per (difference, scenario), one column per metric."""
    lines = [
        f"# {title}",
        "",
        f"Seeds {_seed_text(seeds)}. Each cell: mean of (variant - base) over the seeds both ran, "
        "[95 % paired bootstrap interval]; * where the Wilcoxon signed-rank p < 0.05. Idle and CO2 "
        "are SPEC 4's sums over decision ticks; trip delay is SUMO's time loss plus depart delay "
        "per trip; 'cut' is the change in the share of runs cut at max_time (gridlock).",
        "",
    ]
    metrics = [m for m in METRICS if m in set(table.metric)]
    for direction, part in table.groupby("direction", sort=False):
        lines += [f"## {direction}", ""]
        head = ["difference", "S", "n", *[METRICS[m][0] for m in metrics]]
        lines += ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
        for (diff, scenario), cell in part.groupby(["difference", "scenario"], sort=False):
            by = cell.set_index("metric")
            vals = [_cell(by.loc[m], METRICS[m][1]) for m in metrics]
            lines.append(
                f"| {diff} | {scenario} | {int(by.n.iloc[0])} | " + " | ".join(vals) + " |"
            )
        lines.append("")
    return "\n".join(lines)


def base_means(plans: Sequence[Plan]) -> str:
    """Every controller's own means per scenario (the bases and each variant), per sweep."""
    head = (
        "| controller | sweep | S | n | idle (s) | CO2 (M mg) | switches | trip delay (s) | cut |"
    )
    lines = ["## Means", "", head, "|" + " --- |" * 9]
    for plan in plans:
        runs = _runs(plan)
        if not len(runs):
            continue
        key = plan.variants[0].scenario_key
        for name in dict.fromkeys(v.name for v in plan.variants):
            for scenario, r in runs[runs.controller == name].groupby("scenario"):
                lines.append(
                    f"| {name} | {key} | {scenario} | {len(r)} | {r.cum_idle.mean():.0f} | "
                    f"{r.cum_co2.mean() * 1e-6:.2f} | {r.switches.mean():.1f} | "
                    f"{r.trip_delay.mean():.1f} | {int(r.truncated.sum())} |"
                )
    return "\n".join(lines) + "\n"


def _seed_text(seeds: Sequence[int]) -> str:
    s = sorted(seeds)
    if s == list(range(s[0], s[-1] + 1)):
        return f"{s[0]}-{s[-1]}" if len(s) > 1 else str(s[0])
    return ", ".join(map(str, s))


def write_outputs(
    plans: Sequence[Plan], out: Path, seeds: Sequence[int], title: str
) -> pd.DataFrame:
    """ablation.csv and ablation.md in ``out``; returns the table."""
    table = all_effects(plans)
    atomic_write(out / "ablation.csv", lambda t: table.to_csv(t, index=False))
    text = markdown(table, seeds, title) + "\n" + base_means(plans)
    atomic_write(out / "ablation.md", lambda t: Path(t).write_text(text))
    return table
