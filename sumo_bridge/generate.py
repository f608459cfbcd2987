"""Scenario generator: node/edge/connection/tllogic files, `netconvert`, a deterministic route file.

Results are cached under `.cache/scenarios/<name>-<hash>/`, keyed by the content hash of the
scenario's network, signal, vehicle types and demand plus the SUMO version and GENERATOR_VERSION.
Demand (SPEC 2): the multiplier m(t) is log-linear between knots and holds the last knot's value
after it. A deterministic stream with base headway h departs at t_0 = 0, t_{k+1} = t_k + h / m(t_k).
An irregular stream of n vehicles with a profile (the heavy vehicles: piecewise-constant weights
w_j on bins [e_j, e_{j+1}), cumulative W, and a gap shape k) departs at W^{-1}(S_i / S_{n+1}), where
S_i = g_1 + ... + g_i and g_1..g_{n+1} ~ Gamma(k) iid: a renewal process with Gamma(k) gaps in the
profile's time, conditioned on its count (k = 1: an inhomogeneous Poisson process; larger k: more
regular). Without a profile it departs at M^{-1}(u_(i) M(end)), where M is the cumulative
multiplier and u_(1) <= ... <= u_(n) are sorted uniforms (a Poisson process with intensity
proportional to m(t), conditioned on its count). Either generator is seeded by the demand seed and
the stream's index.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from xml.sax.saxutils import quoteattr

import msgspec
import numpy as np
import sumo
from scipy import signal

from sumo_bridge.resources import cache_dir
from sumo_bridge.scenario import Demand, GeneratedNetwork, Profile, Scenario, Stream

GENERATOR_VERSION = "1"
MODULATION_KEY = 1_000_003  # the shared modulation's generator: [demand seed, this]
CACHE_DIR = cache_dir("scenarios")


def sumo_version() -> str:
    """The installed SUMO (eclipse-sumo / libsumo) version, recorded in every result."""
    return metadata.version("eclipse-sumo")


def sumo_binary(name: str) -> str:
    """Path of a SUMO binary from the pip package (no SUMO_HOME set-up by hand)."""
    path = Path(sumo.SUMO_HOME) / "bin" / name
    if not path.is_file():
        raise FileNotFoundError(f"SUMO binary {name!r} not found at {path}")
    return str(path)


@dataclass(frozen=True)
class SumoFiles:
    """The SUMO inputs of a scenario: a network and its route files (absolute paths)."""

    net_file: str
    route_files: tuple[str, ...]


# ----------------------------------------------------------------------------------------------
# Demand


def multiplier(demand: Demand, t: np.ndarray | float) -> np.ndarray:
    """m(t): log-linear between knots, constant outside them (SPEC 2)."""
    kt = np.array([k[0] for k in demand.knots], dtype=np.float64)
    km = np.log(np.array([k[1] for k in demand.knots], dtype=np.float64))
    return np.exp(np.interp(np.asarray(t, dtype=np.float64), kt, km))


def _cumulative(demand: Demand, grid_step: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    grid = np.arange(0.0, demand.end + grid_step / 2, grid_step)
    m = multiplier(demand, grid)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (m[1:] + m[:-1]) * np.diff(grid))])
    return grid, cum


def stream_departures(demand: Demand, stream: Stream, index: int) -> np.ndarray:
    """Unrounded departure times of one stream (index = its position in demand.streams)."""
    if stream.base_headway is not None:
        times = np.empty(stream.count, dtype=np.float64)
        t = 0.0
        for k in range(stream.count):
            times[k] = t
            t += stream.base_headway / float(multiplier(demand, t))
        if stream.count and times[-1] > demand.end:
            raise ValueError(
                f"demand.streams[{index}] ({stream.route}/{stream.vtype}): {stream.count} vehicles "
                f"at base headway {stream.base_headway} s run past demand.end = {demand.end} s"
            )
        return times
    rng = np.random.default_rng([demand.seed, index])
    if stream.profile is not None:
        gaps = rng.gamma(stream.profile.shape, size=stream.count + 1)
        u = np.cumsum(gaps)[:-1] / gaps.sum()
        if demand.modulation is None or demand.modulation.sigma == 0:
            return profile_inverse(stream.profile, u)
        grid, factor = modulation(demand)
        return modulated_inverse(stream.profile, grid, factor, u)
    grid, cum = _cumulative(demand)
    u = np.sort(rng.uniform(size=stream.count)) * cum[-1]
    return np.interp(u, cum, grid)


def modulation(demand: Demand, step_s: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The day's shared factor exp(sigma Z - sigma^2 / 2) on a grid of ``step_s`` over [0, end]:
    Z an Ornstein-Uhlenbeck process (unit variance, correlation exp(-|dt| / tau_s)) drawn from the
    demand seed, the same for every stream of the day (so their heavy vehicles bunch together)."""
    mod = demand.modulation
    assert mod is not None
    grid = np.arange(0.0, demand.end + step_s / 2, step_s)
    rng = np.random.default_rng([demand.seed, MODULATION_KEY])
    a = np.exp(-step_s / mod.tau_s)
    e = rng.standard_normal(grid.size)
    e[1:] *= np.sqrt(1 - a * a)
    z = signal.lfilter([1.0], [1.0, -a], e)  # AR(1), z_i = a z_(i-1) + e_i: the OU process
    return grid, np.exp(mod.sigma * z - mod.sigma**2 / 2)


def modulated_inverse(
    profile: Profile, grid: np.ndarray, factor: np.ndarray, u: np.ndarray
) -> np.ndarray:
    """The inverse of the cumulative of (profile intensity x factor) on ``grid``, normalised."""
    weight = np.diff(profile_cdf(profile, grid)) * 0.5 * (factor[1:] + factor[:-1])
    cum = np.concatenate([[0.0], np.cumsum(weight)])
    return np.interp(u * cum[-1], cum, grid)


def profile_cdf(profile: Profile, t: np.ndarray | float) -> np.ndarray:
    """W(t) / W(end): the profile's cumulative weight, piecewise linear through the bin edges."""
    edges = np.asarray(profile.edges, dtype=np.float64)
    cum = np.concatenate([[0.0], np.cumsum(profile.weights)])
    return np.interp(np.asarray(t, dtype=np.float64), edges, cum / cum[-1])


def profile_inverse(profile: Profile, u: np.ndarray) -> np.ndarray:
    """W^{-1}(u W(end)) for u in [0, 1); bins of weight 0 receive no departures."""
    edges = np.asarray(profile.edges, dtype=np.float64)
    cum = np.concatenate([[0.0], np.cumsum(profile.weights)])
    cum = cum / cum[-1]
    # the bin with cum[j] <= u < cum[j+1]: never one of weight 0
    j = np.clip(np.searchsorted(cum, u, side="right") - 1, 0, len(edges) - 2)
    width = np.maximum(cum[j + 1] - cum[j], np.finfo(np.float64).tiny)
    return edges[j] + (u - cum[j]) / width * (edges[j + 1] - edges[j])


def route_xml(scenario: Scenario) -> str:
    """The route file text: vtypes, routes, then vehicles sorted by rounded departure time."""
    demand = scenario.demand
    if demand is None:
        raise ValueError(f"scenario {scenario.name!r} has no [demand] to generate routes from")
    vehicles = []
    for i, s in enumerate(demand.streams):
        times = np.round(stream_departures(demand, s, i), demand.depart_decimals)
        for k, t in enumerate(times):
            vid = f"{s.vtype}_{s.route}_l{s.depart_lane}_{k}"
            vehicles.append((float(t), i, k, vid, s))
    vehicles.sort(key=lambda v: (v[0], v[1], v[2]))
    ids = [v[3] for v in vehicles]
    if len(set(ids)) != len(ids):
        raise ValueError("two streams share route, vtype and depart lane: vehicle ids collide")
    lines = ["<?xml version='1.0' encoding='utf-8'?>", "<routes>"]
    for vt in scenario.vtypes:
        attrs = " ".join(f"{k}={quoteattr(v)}" for k, v in vt.attrs)
        lines.append(f"<vType id={quoteattr(vt.id)} {attrs}/>")
    for r in demand.routes:
        lines.append(f"<route id={quoteattr(r.id)} edges={quoteattr(' '.join(r.edges))} />")
    fmt = f"{{:.{demand.depart_decimals}f}}"
    for t, _, _, vid, s in vehicles:
        lines.append(
            f'<vehicle id="{vid}" type="{s.vtype}" route="{s.route}" depart="{fmt.format(t)}" '
            f'departLane="{s.depart_lane}" />'
        )
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------------
# Network


def _network_inputs(net: GeneratedNetwork, scenario: Scenario) -> dict[str, str]:
    nod = (
        ["<nodes>"]
        + [f'    <node id="{n.id}" x="{n.x!r}" y="{n.y!r}" type="{n.type}"/>' for n in net.nodes]
        + ["</nodes>"]
    )
    edg = (
        ["<edges>"]
        + [
            f'    <edge id="{e.id}" from="{e.from_node}" to="{e.to_node}" numLanes="{e.lanes}" '
            f'speed="{e.speed!r}"/>'
            for e in net.edges
        ]
        + ["</edges>"]
    )
    con = (
        ["<connections>"]
        + [
            f'    <connection from="{c.from_edge}" to="{c.to_edge}" fromLane="{c.from_lane}" '
            f'toLane="{c.to_lane}"' + (f' dir="{c.dir}"' if c.dir else "") + "/>"
            for c in net.connections
        ]
        + ["</connections>"]
    )
    sig = scenario.signal
    tll = [
        "<tlLogics>",
        f'    <tlLogic id="{sig.tls_id}" type="static" programID="0" offset="0">',
        *(f'        <phase duration="{p.duration:g}" state="{p.state}"/>' for p in sig.program),
        "    </tlLogic>",
        "</tlLogics>",
    ]
    return {
        "nod.xml": "\n".join(nod) + "\n",
        "edg.xml": "\n".join(edg) + "\n",
        "con.xml": "\n".join(con) + "\n",
        "tll.xml": "\n".join(tll) + "\n",
    }


def _build_into(scenario: Scenario, out: Path) -> None:
    net = scenario.network
    assert isinstance(net, GeneratedNetwork)
    stem = scenario.name
    for suffix, text in _network_inputs(net, scenario).items():
        (out / f"{stem}.{suffix}").write_text(text)
    cmd = [
        sumo_binary("netconvert"),
        "--node-files", f"{stem}.nod.xml",
        "--edge-files", f"{stem}.edg.xml",
        "--connection-files", f"{stem}.con.xml",
        "--tllogic-files", f"{stem}.tll.xml",
        *net.netconvert_options,
        "--output-file", f"{stem}.net.xml",
        "--no-warnings", "true",
    ]  # fmt: skip
    proc = subprocess.run(cmd, cwd=out, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(
            f"netconvert failed for scenario {scenario.name!r} (rc {proc.returncode}): "
            f"{proc.stderr.strip() or proc.stdout.strip()}"
        )
    (out / f"{stem}.rou.xml").write_text(route_xml(scenario))


def check_network(scenario: Scenario, net_file: str) -> int:
    """The scenario's edges, light and phases exist in the network; errors name what is missing.
    Returns the number of phases of the scenario's traffic-light program."""
    edges: set[str] = set()
    phases: dict[str, int] = {}
    for _, el in ET.iterparse(net_file):
        if el.tag == "edge" and el.get("function") != "internal":
            edges.add(el.get("id", ""))
        elif el.tag == "tlLogic":
            phases[el.get("id", "")] = max(
                phases.get(el.get("id", ""), 0), len(el.findall("phase"))
            )
    where = f"scenario {scenario.name!r} ({net_file})"
    for d, name in zip(scenario.directions, ("NS", "EW"), strict=True):
        missing = [e for e in d if e not in edges]
        if missing:
            raise ValueError(f"{where}: directions.{name}: edges {missing} are not in the network")
    dist = scenario.disturbances
    if dist.accident and dist.accident_edge not in edges:
        raise ValueError(f"{where}: disturbances.accident_edge {dist.accident_edge!r} not found")
    sig = scenario.signal
    if sig.tls_id not in phases:
        raise ValueError(f"{where}: signal.tls_id {sig.tls_id!r} has no tlLogic in the network")
    if max(*sig.action_phases, sig.start_phase) >= phases[sig.tls_id]:
        raise ValueError(
            f"{where}: signal.action_phases {sig.action_phases} beyond the "
            f"{phases[sig.tls_id]}-phase program of {sig.tls_id!r}"
        )
    return phases[sig.tls_id]


def day_seed(demand: Demand | None, run_seed: int) -> int | None:
    """A run's demand seed: the scenario's for one fixed day (days = "fixed", the published
    protocol), the scenario's plus the run's seed for a fresh day per run (days = "per_seed"; run
    seed 0 gets the fixed day); None without a [demand]."""
    if demand is None:
        return None
    return demand.seed + int(run_seed) if demand.days == "per_seed" else demand.seed


def day_files(scenario: Scenario, files: SumoFiles, run_seed: int) -> SumoFiles:
    """The SUMO files of one run: ``files`` (build_scenario's), with a fresh day's route file
    (made once, beside the network) when the scenario draws a day per run seed."""
    demand = scenario.demand
    generated = isinstance(scenario.network, GeneratedNetwork)
    if demand is None or demand.days == "fixed" or not generated:
        return files
    seed = day_seed(demand, run_seed)
    path = Path(files.net_file).with_name(f"{scenario.name}.day{seed}.rou.xml")
    if not path.is_file():
        day = scenario.replace(demand=msgspec.structs.replace(demand, seed=seed))
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", dir=path.parent)
        with os.fdopen(fd, "w") as f:
            f.write(route_xml(day))
        os.replace(tmp, path)  # atomic: a concurrent writer's identical file may win
    return SumoFiles(files.net_file, (str(path),))


def build_scenario(scenario: Scenario, cache_dir: Path | str | None = None) -> SumoFiles:
    """The SUMO files of a scenario: a user's own files (checked against the scenario's edges
    and light), or generated and cached."""
    net = scenario.network
    if not isinstance(net, GeneratedNetwork):
        if not scenario.is_network:  # a network scenario was checked when it was loaded
            check_network(scenario, net.net_file)
        return SumoFiles(net.net_file, net.route_files)
    root = Path(cache_dir) if cache_dir is not None else CACHE_DIR
    key = scenario.content_hash(extra=f"sumo={sumo_version()};gen={GENERATOR_VERSION}")
    final = root / f"{scenario.name}-{key}"
    files = SumoFiles(
        str(final / f"{scenario.name}.net.xml"), (str(final / f"{scenario.name}.rou.xml"),)
    )
    if Path(files.net_file).is_file() and Path(files.route_files[0]).is_file():
        return files
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{scenario.name}-", dir=root))
    try:
        _build_into(scenario, tmp)
        try:
            os.rename(tmp, final)  # atomic: a concurrent builder's identical result may win
        except OSError:
            if not Path(files.net_file).is_file():
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return files
