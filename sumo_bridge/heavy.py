"""The heavy vehicles' departure profiles, fitted to a route file (the published one, SPEC 2).

Per irregular stream (route, vtype) the profile is the stream's histogram of departures on bins of
`bin_s` seconds: piecewise-constant weights w_j (sumo_bridge.scenario.Profile). Its cumulative W
maps departure times to the profile's time, where a stream is modelled as a renewal process with
Gamma(k) gaps, conditioned on its count (sumo_bridge.generate.stream_departures). The shape k is
one number for all streams, fitted by indirect inference: the statistic is the mean over streams of
the mean log spacing, mean_i log((n + 1) d_i) over the n + 1 spacings d_i of W(t) / W(end) (the
sufficient statistic of k in a Dirichlet(k, ..., k) of spacings); the same statistic computed on
replicates generated from the fitted profiles and refitted to their own histograms (as the
published file was) has, as a function of k, the published value at k-hat (scipy brentq, common
random numbers across k). Refitting each replicate's histogram matters: a histogram fitted to the
sample itself makes its spacings look more regular than they are.

The fitted values are written into a scenario TOML between two marker lines
(`write_profiles`), so that the rest of the file, its comments included, stays as written.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from pathlib import Path

import msgspec
import numpy as np
from scipy import optimize, stats

from sumo_bridge.config import read_toml
from sumo_bridge.generate import profile_cdf, stream_departures
from sumo_bridge.scenario import Demand, Modulation, Profile, Scenario, Stream, parse_scenario

BEGIN_MARK = (
    "# --- heavy-vehicle profiles: fitted by `python -m benchmarks.heavy_profile --write` ---"
)
END_MARK = "# --- end of heavy-vehicle profiles ---"
SHAPE_BOUNDS = (0.2, 20.0)  # k-hat is searched in here


def route_departures(route_file: str | Path) -> dict[tuple[str, str], np.ndarray]:
    """Sorted departure times per (route, vtype) of a route file's <vehicle> entries."""
    out: dict[tuple[str, str], list[float]] = {}
    for v in ET.parse(route_file).getroot().iter("vehicle"):
        out.setdefault((v.get("route", ""), v.get("type", "")), []).append(float(v.get("depart")))
    return {k: np.sort(np.array(t)) for k, t in out.items()}


def irregular_streams(demand: Demand) -> list[tuple[int, Stream]]:
    """(index, stream) of every stream without a base headway: the heavy vehicles."""
    return [(i, s) for i, s in enumerate(demand.streams) if s.base_headway is None]


def profile_name(stream: Stream) -> str:
    return f"{stream.vtype}_{stream.route}"


def bin_edges(end: float, bin_s: float) -> tuple[float, ...]:
    """0, bin_s, 2 bin_s, ..., end (the last bin shorter when bin_s does not divide end)."""
    edges = [*np.arange(0.0, end, bin_s, dtype=np.float64), end]
    return tuple(float(e) for e in edges)


def histogram_profile(name: str, times: np.ndarray, edges: tuple[float, ...], shape: float = 1.0):
    """The profile whose weights are the departures' counts per bin."""
    counts, _ = np.histogram(times, bins=np.asarray(edges))
    return Profile(name, edges, tuple(float(c) for c in counts), shape)


def log_spacing_stat(samples: list[np.ndarray], edges: tuple[float, ...]) -> float:
    """Mean over samples of mean_i log((n + 1) d_i), spacings d of each sample in the time of its
    own histogram profile (module docstring)."""
    values = []
    for t in samples:
        u = profile_cdf(histogram_profile("", t, edges), t)
        d = np.diff(np.concatenate([[0.0], np.sort(u), [1.0]])) * (len(t) + 1)
        values.append(np.log(np.maximum(d, 1e-12)).mean())
    return float(np.mean(values))


def _replicate(
    profiles: list[Profile], counts: list[int], shape: float, key: int, decimals: int,
    modulation: Modulation | None,
):  # fmt: skip
    out = []
    end = profiles[0].edges[-1]
    for j, (p, n) in enumerate(zip(profiles, counts, strict=True)):
        demand = Demand(end, ((0.0, 1.0),), decimals, key, (), (), modulation)
        s = Stream("", "", n, 0, profile=msgspec.structs.replace(p, shape=shape))
        out.append(np.round(stream_departures(demand, s, j), decimals))
    return out


def fit_shape(
    samples: list[np.ndarray],
    edges: tuple[float, ...],
    replicates: int = 200,
    seed: int = 0,
    decimals: int = 2,
    modulation: Modulation | None = None,
) -> float:
    """k-hat: the gap shape whose replicates' mean log-spacing statistic equals the samples'
    (replicates drawn with the demand's shared ``modulation``, if any)."""
    target = log_spacing_stat(samples, edges)
    profiles = [histogram_profile("", t, edges) for t in samples]
    counts = [len(t) for t in samples]

    def gap(shape: float) -> float:
        reps = [
            log_spacing_stat(
                _replicate(profiles, counts, shape, seed * 100_003 + r, decimals, modulation),
                edges,
            )
            for r in range(replicates)
        ]
        return float(np.mean(reps)) - target

    lo, hi = SHAPE_BOUNDS
    if gap(lo) > 0 or gap(hi) < 0:
        raise ValueError(f"the gap shape is outside {SHAPE_BOUNDS}: statistic {target:.4f}")
    return float(optimize.brentq(gap, lo, hi, xtol=1e-3))


# How the gap shape is pooled: one for all streams, one per route (its buses and trucks), or one
# per stream.
SHAPE_POOLS = ("all", "route", "stream")


def shape_group(stream: Stream, pool: str) -> str:
    """The group of streams that share a gap shape under ``pool`` (SHAPE_POOLS)."""
    if pool not in SHAPE_POOLS:
        raise ValueError(f"shape pool {pool!r}: expected one of {SHAPE_POOLS}")
    return {"all": "all", "route": stream.route, "stream": profile_name(stream)}[pool]


@dataclasses.dataclass(frozen=True)
class Fit:
    profiles: dict[int, Profile]  # stream index -> fitted profile
    shapes: dict[str, float]  # shape group (shape_group) -> its fitted shape
    bin_s: float
    pool: str = "route"


def fit_profiles(
    scenario: Scenario,
    route_file: str | Path,
    bin_s: float = 360.0,
    replicates: int = 200,
    pool: str = "route",
) -> Fit:
    """Per irregular stream of the scenario, its histogram profile in `route_file`, and a gap
    shape per group of streams (``pool``, SHAPE_POOLS). The route file must hold each stream with
    the stream's count."""
    demand = scenario.demand
    if demand is None:
        raise ValueError(f"scenario {scenario.name!r} has no [demand]")
    published = route_departures(route_file)
    edges = bin_edges(demand.end, bin_s)
    samples = {}
    for i, s in irregular_streams(demand):
        t = published.get((s.route, s.vtype))
        if t is None or len(t) != s.count:
            got = 0 if t is None else len(t)
            raise ValueError(
                f"{route_file}: {got} vehicles of route {s.route!r} and type {s.vtype!r}; "
                f"demand.streams[{i}] has count {s.count}"
            )
        samples[i] = t
    groups: dict[str, list[int]] = {}
    for i in samples:
        groups.setdefault(shape_group(demand.streams[i], pool), []).append(i)
    shapes = {
        g: round(fit_shape([samples[i] for i in idx], edges, replicates,
                           decimals=demand.depart_decimals, modulation=demand.modulation), 3)
        for g, idx in groups.items()
    }  # fmt: skip
    profiles = {
        i: histogram_profile(
            profile_name(demand.streams[i]), t, edges, shapes[shape_group(demand.streams[i], pool)]
        )
        for i, t in samples.items()
    }
    return Fit(profiles, shapes, bin_s, pool)


def load_without_profiles(toml_path: str | Path) -> Scenario:
    """A scenario TOML with its streams' profiles removed (they follow m(t)): what a fit starts
    from, whatever state the file's profiles are in."""
    table = read_toml(toml_path, "scenario")
    demand = table.get("demand", {})
    demand.pop("profiles", None)
    for stream in demand.get("streams", []):
        stream.pop("profile", None)
    return parse_scenario(table, str(toml_path))


def with_profiles(scenario: Scenario, profiles: dict[int, Profile | None]) -> Scenario:
    """The scenario with the given streams' profiles replaced (None: follow m(t))."""
    demand = scenario.demand
    assert demand is not None
    streams = tuple(
        msgspec.structs.replace(s, profile=profiles[i]) if i in profiles else s
        for i, s in enumerate(demand.streams)
    )
    return msgspec.structs.replace(
        scenario, demand=msgspec.structs.replace(demand, streams=streams)
    )


def generated_departures(scenario: Scenario) -> dict[tuple[str, str], np.ndarray]:
    """Per irregular stream (route, vtype): its departures as written (rounded)."""
    demand = scenario.demand
    assert demand is not None
    return {
        (s.route, s.vtype): np.sort(
            np.round(stream_departures(demand, s, i), demand.depart_decimals)
        )
        for i, s in irregular_streams(demand)
    }


def file_departures(
    route_file: str | Path, scenario: Scenario
) -> dict[tuple[str, str], np.ndarray]:
    """A route file's departures of the scenario's irregular streams, keyed as
    generated_departures."""
    assert scenario.demand is not None
    published = route_departures(route_file)
    return {(s.route, s.vtype): published[(s.route, s.vtype)]
            for _, s in irregular_streams(scenario.demand)}  # fmt: skip


def ks_pvalues(scenario: Scenario, route_file: str | Path) -> dict[tuple[str, str], float]:
    """Two-sample KS p-value per irregular stream: generated against the route file's."""
    published = route_departures(route_file)
    return {
        k: float(stats.ks_2samp(t, published[k]).pvalue)
        for k, t in generated_departures(scenario).items()
    }


def cross_pairs(departures: dict[tuple[str, str], np.ndarray], window_s: float) -> float:
    """Mean over departures of the other streams' departures within +-window_s: how much streams
    bunch together (independent streams: about 2 window_s times the others' mean rate)."""
    streams = [np.sort(t) for t in departures.values()]
    hits = sum(
        int((np.searchsorted(b, a + window_s) - np.searchsorted(b, a - window_s)).sum())
        for i, a in enumerate(streams)
        for j, b in enumerate(streams)
        if i != j
    )
    return hits / sum(len(a) for a in streams)


def day(scenario: Scenario, demand_seed: int) -> Scenario:
    """The scenario with another demand seed (another day of irregular departures)."""
    assert scenario.demand is not None
    return msgspec.structs.replace(
        scenario, demand=msgspec.structs.replace(scenario.demand, seed=demand_seed)
    )


def profiles_toml(fit: Fit) -> str:
    """The [demand.profiles.*] tables of a fit, between the marker lines."""
    lines = [
        BEGIN_MARK,
        f"# Per stream: departures per {fit.bin_s:g}-s bin of the published route file; gaps",
        f"# Gamma(shape) in the profile's time, the shape fitted per {fit.pool}:",
        "# " + ", ".join(f"{g} {k:g}" for g, k in fit.shapes.items()) + ".",
    ]
    for p in fit.profiles.values():
        lines += [
            f"[demand.profiles.{p.name}]",
            "edges = [" + ", ".join(f"{e:g}" for e in p.edges) + "]",
            "weights = [" + ", ".join(f"{w:g}" for w in p.weights) + "]",
            f"shape = {p.shape:g}",
        ]
    lines.append(END_MARK)
    return "\n".join(lines) + "\n"


def write_profiles(toml_path: str | Path, fit: Fit) -> None:
    """Replace the marked block of a scenario TOML with the fit (the block must exist once)."""
    path = Path(toml_path)
    text = path.read_text()
    start, stop = text.find(BEGIN_MARK), text.find(END_MARK)
    if start < 0 or stop < start or text.count(BEGIN_MARK) != 1:
        raise ValueError(f"{path}: needs one block from {BEGIN_MARK!r} to {END_MARK!r}")
    stop = text.index("\n", stop) + 1 if "\n" in text[stop:] else len(text)
    path.write_text(text[:start] + profiles_toml(fit) + text[stop:])
