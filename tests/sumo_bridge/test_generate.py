"""The generated `paper` scenario against the published SUMO files (../shared/reference/sumo/).

Heavy vehicles follow per-stream profiles fitted to the published file (`python -m
benchmarks.heavy_profile`, sumo_bridge.heavy): the test is a two-sample Kolmogorov-Smirnov test
(scipy.stats.ks_2samp) of the generated against the published departure times per stream (route
and vehicle type) at alpha = 0.05; the generator is seeded, so the outcome is fixed (measured p:
0.345 to 0.834 with the per-route gap shapes and the shared modulation; departing in proportion to
m(t) instead, bus e_to_w gives p = 0.0075). Other days: tests/sumo_bridge/test_generate_days.py.
"""

import collections
import re
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import msgspec
import numpy as np
import pytest
from scipy import stats

from sumo_bridge.generate import (
    build_scenario,
    multiplier,
    profile_cdf,
    profile_inverse,
    route_xml,
    stream_departures,
)
from sumo_bridge.scenario import (
    SCENARIO_DIR,
    Demand,
    Profile,
    ScenarioError,
    Stream,
    load_scenario,
    parse_scenario,
)

HEAVY = [(v, r) for v in ("bus", "truck") for r in ("e_to_w", "w_to_e", "n_to_s", "s_to_n")]
SPEC_COUNTS = {"bus": {"e_to_w": 72, "w_to_e": 72, "n_to_s": 46, "s_to_n": 46},
               "truck": {"e_to_w": 46, "w_to_e": 46, "n_to_s": 32, "s_to_n": 32}}  # fmt: skip


@pytest.fixture(scope="module")
def paper_files(tmp_path_factory):
    return build_scenario(load_scenario("paper"), tmp_path_factory.mktemp("cache"))


def _net(path):
    root = ET.parse(path).getroot()
    edges = {}
    for e in root.iter("edge"):
        if e.get("function") == "internal":
            continue
        edges[e.get("id")] = {
            lane.get("id"): (int(lane.get("index")), float(lane.get("length")), lane.get("speed"))
            for lane in e.iter("lane")
        }
    conns = sorted(
        (c.get("from"), c.get("to"), c.get("fromLane"), c.get("toLane"), c.get("dir"),
         c.get("tl"), c.get("linkIndex"))
        for c in root.iter("connection")
        if not c.get("from").startswith(":")
    )  # fmt: skip
    tls = {
        t.get("id"): [(p.get("state"), float(p.get("duration"))) for p in t.iter("phase")]
        for t in root.iter("tlLogic")
    }
    return edges, conns, tls


def _vehicles(path):
    return [
        (v.get("id"), v.get("type"), v.get("route"), float(v.get("depart")), v.get("departLane"))
        for v in ET.parse(path).getroot().iter("vehicle")
    ]


def test_build_scenario__network_equals_published(paper_files, reference_dir):
    gen_edges, gen_conns, gen_tls = _net(paper_files.net_file)
    ref_edges, ref_conns, ref_tls = _net(reference_dir / "sumo" / "intersection2.net.xml")
    assert gen_edges.keys() == ref_edges.keys()
    for eid, lanes in ref_edges.items():
        assert gen_edges[eid].keys() == lanes.keys(), eid
        for lid, (index, length, speed) in lanes.items():
            g_index, g_length, g_speed = gen_edges[eid][lid]
            assert (g_index, g_speed) == (index, speed), lid
            assert abs(g_length - length) <= 0.1, lid
    assert gen_edges["north_in"]["north_in_0"][1] == pytest.approx(189.60, abs=0.1)
    assert gen_conns == ref_conns
    assert gen_tls == ref_tls
    assert gen_tls["center"][0] == ("GGGrrrGGGrrr", 42.0)


def test_build_scenario__route_counts_per_route_and_class_equal_published(
    paper_files, reference_dir
):
    gen = _vehicles(paper_files.route_files[0])
    ref = _vehicles(reference_dir / "sumo" / "intersection2.rou.xml")
    assert len(gen) == len(ref) == 1859
    key = lambda v: (v[1], v[2], v[4])  # noqa: E731
    assert collections.Counter(map(key, gen)) == collections.Counter(map(key, ref))
    assert {v[0] for v in gen} == {v[0] for v in ref}  # same vehicle ids
    departs = [v[3] for v in gen]
    assert departs == sorted(departs)


def test_build_scenario__car_departures_within_1s_of_published(paper_files, reference_dir):
    gen = {v[0]: v[3] for v in _vehicles(paper_files.route_files[0]) if v[1] == "car"}
    ref = {v[0]: v[3] for v in _vehicles(reference_dir / "sumo" / "intersection2.rou.xml")}
    diffs = np.array([abs(gen[k] - ref[k]) for k in gen])
    assert len(diffs) == 1859 - 144 - 92 - 92 - 64
    assert diffs.max() < 1.0
    assert np.median(diffs) < 0.05


@pytest.mark.parametrize(("vtype", "route"), HEAVY)
def test_build_scenario__heavy_departures_per_stream_pass_ks_against_published(
    paper_files, reference_dir, vtype, route
):
    def departs(path):
        return np.array([v[3] for v in _vehicles(path) if v[1] == vtype and v[2] == route])

    gen = departs(paper_files.route_files[0])
    ref = departs(reference_dir / "sumo" / "intersection2.rou.xml")
    assert len(gen) == len(ref) == SPEC_COUNTS[vtype][route]
    assert stats.ks_2samp(gen, ref).pvalue > 0.05
    assert gen.min() >= 0 and gen.max() <= 3600


def test_build_scenario__heavy_totals_per_axis_equal_spec2(paper_files):
    gen = _vehicles(paper_files.route_files[0])
    for axis, routes, total, bus_pct, truck_pct in (
        ("EW", {"e_to_w", "w_to_e", "e_to_n", "w_to_s"}, 1204, 12.0, 7.6),
        ("NS", {"n_to_s", "s_to_n", "n_to_w", "s_to_e"}, 655, 14.0, 9.8),
    ):
        types = collections.Counter(v[1] for v in gen if v[2] in routes)
        assert types.total() == total, axis
        assert 100 * types["bus"] / total == pytest.approx(bus_pct, abs=0.05), axis
        assert 100 * types["truck"] / total == pytest.approx(truck_pct, abs=0.05), axis
    lanes = {v[4] for v in gen if v[1] != "car"}
    assert lanes == {"1"}  # SPEC 2: heavy vehicles depart on lane 1


def test_route_xml__deterministic_and_cached(paper_files, tmp_path):
    sc = load_scenario("paper")
    text = route_xml(sc)
    assert text == route_xml(sc)
    assert Path(paper_files.route_files[0]).read_text() == text
    again = build_scenario(sc, tmp_path)
    assert Path(again.route_files[0]).read_text() == text
    mtime = Path(again.net_file).stat().st_mtime_ns
    assert build_scenario(sc, tmp_path) == again  # cache hit: no rebuild
    assert Path(again.net_file).stat().st_mtime_ns == mtime


def test_multiplier__knots_and_log_linear_between():
    demand = load_scenario("paper").demand
    assert multiplier(demand, [0, 900, 1200, 3300, 3600]).tolist() == pytest.approx([1, 2, 8, 1, 1])
    assert float(multiplier(demand, 450)) == pytest.approx(np.sqrt(2))  # geometric midpoint


def test_stream_departures__headway_is_base_over_m():
    demand = load_scenario("paper").demand
    i, stream = next(
        (i, s) for i, s in enumerate(demand.streams) if s.route == "e_to_w" and s.vtype == "car"
    )
    t = stream_departures(demand, stream, i)
    assert t[0] == 0 and len(t) == 269
    np.testing.assert_allclose(np.diff(t), 48.0 / multiplier(demand, t[:-1]))


def test_build_scenario__user_files_checked_against_scenario(reference_dir):
    sc = load_scenario("reference")
    files = build_scenario(sc)
    assert files.net_file == str(reference_dir / "sumo" / "intersection2.net.xml")
    bad = msgspec.structs.replace(sc, directions=(("north_in", "nowhere_in"), sc.directions[1]))
    with pytest.raises(ValueError, match=r"directions\.NS: edges \['nowhere_in'\]"):
        build_scenario(bad)
    bad = msgspec.structs.replace(
        sc, signal=msgspec.structs.replace(sc.signal, action_phases=(0, 7))
    )
    with pytest.raises(ValueError, match="action_phases"):
        build_scenario(bad)
    bad = msgspec.structs.replace(sc, signal=msgspec.structs.replace(sc.signal, tls_id="west"))
    with pytest.raises(ValueError, match="tls_id 'west'"):
        build_scenario(bad)


def _profile(weights, shape=1.0, edges=None):
    edges = edges or tuple(float(e) for e in np.linspace(0, 3600, len(weights) + 1))
    return Profile("p", edges, tuple(float(w) for w in weights), shape)


def _departures(profile, n, seed=1):
    demand = Demand(3600.0, ((0.0, 1.0),), 2, seed, (), ())
    return stream_departures(demand, Stream("r", "bus", n, 1, profile=profile), 0)


def test_profile_inverse__inverts_cdf_and_skips_empty_bins():
    p = _profile([2, 0, 1, 0, 3], edges=(0.0, 100.0, 200.0, 500.0, 600.0, 1000.0))
    u = np.linspace(0, 1, 1001)[:-1]
    t = profile_inverse(p, u)
    np.testing.assert_allclose(profile_cdf(p, t), u, atol=1e-12)
    empty = ((t > 100) & (t < 200)) | ((t > 500) & (t < 600))
    assert not empty.any()
    # brute force: the first grid time whose cumulative weight reaches u
    grid = np.linspace(0, 1000, 100_001)
    brute = grid[np.searchsorted(profile_cdf(p, grid), u[1::37])]
    np.testing.assert_allclose(t[1::37], brute, atol=0.02)


def test_stream_departures__profile_shape1_is_poisson_with_its_intensity():
    p = _profile([1, 4, 2, 0, 3])
    t = _departures(p, 4000)
    assert np.all(np.diff(t) >= 0) and t.min() >= 0 and t.max() <= 3600
    assert stats.kstest(t, lambda x: profile_cdf(p, x)).pvalue > 0.01
    counts, _ = np.histogram(t, np.asarray(p.edges))
    assert counts[3] == 0
    # Poisson: spacings in the profile's time are exponential (coefficient of variation 1)
    d = np.diff(profile_cdf(p, t))
    assert d.std() / d.mean() == pytest.approx(1.0, abs=0.05)


@pytest.mark.parametrize("shape", [0.5, 2.0, 6.0])
def test_stream_departures__profile_gaps_are_gamma_of_its_shape(shape):
    p = _profile([1, 4, 2, 3], shape=shape)
    d = np.diff(profile_cdf(p, _departures(p, 4000)))
    assert stats.kstest(d / d.mean(), stats.gamma(shape, scale=1 / shape).cdf).pvalue > 0.01


def test_stream_departures__profile_deterministic_per_seed():
    p = _profile([1, 2, 3])
    np.testing.assert_array_equal(_departures(p, 50, seed=3), _departures(p, 50, seed=3))
    assert not np.array_equal(_departures(p, 50, seed=3), _departures(p, 50, seed=4))


def _paper_table() -> dict:
    with open(SCENARIO_DIR / "paper.toml", "rb") as f:
        return tomllib.load(f)


def _bad_profile(edit):
    table = _paper_table()
    edit(table["demand"])
    with pytest.raises(ScenarioError) as err:
        parse_scenario(table, "paper.toml")
    return str(err.value)


def test_parse_scenario__paper_streams_carry_their_fitted_profiles():
    sc = load_scenario("paper")
    heavy = [s for s in sc.demand.streams if s.base_headway is None]
    assert sorted((s.vtype, s.route) for s in heavy) == sorted(HEAVY)
    for s in heavy:
        assert s.profile.name == f"{s.vtype}_{s.route}"
        assert sum(s.profile.weights) == s.count  # the published file's counts per bin
        assert s.profile.edges[0] == 0 and s.profile.edges[-1] == sc.demand.end


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["streams"][8].update(profile="nope"),
         r"paper.toml: demand.streams\[8\].profile: unknown profile 'nope'"),
        (lambda d: d["streams"][0].update(profile="bus_e_to_w"),
         r"demand.streams\[0\].profile: a deterministic stream"),
        (lambda d: d["profiles"]["bus_e_to_w"].update(edges=[0, 360, 360, 3600], weights=[1, 2, 3]),
         r"demand.profiles.bus_e_to_w.edges: bin edges must increase"),
        (lambda d: d["profiles"]["bus_e_to_w"].update(edges=[0, 4000], weights=[1]),
         r"demand.profiles.bus_e_to_w.edges: bin edges must lie in \[0, demand.end"),
        (lambda d: d["profiles"]["bus_e_to_w"].update(weights=[1, 2]),
         r"demand.profiles.bus_e_to_w.weights: 2 weights for 10 bins"),
        (lambda d: d["profiles"]["bus_e_to_w"].update(weights=[0] * 10),
         r"demand.profiles.bus_e_to_w.weights: at least one weight must be > 0"),
        (lambda d: d["profiles"]["bus_e_to_w"].update(weights=[-1] + [1] * 9),
         r"paper.toml: demand.profiles.bus_e_to_w.weights\[0\]: Expected `float` >= 0"),
        (lambda d: d["profiles"]["bus_e_to_w"].update(shape=0),
         r"paper.toml: demand.profiles.bus_e_to_w.shape: Expected `float` > 0"),
        (lambda d: d["profiles"]["bus_e_to_w"].update(bins=3),
         r"paper.toml: demand.profiles.bus_e_to_w: Object contains unknown field `bins`"),
    ],
)  # fmt: skip
def test_parse_scenario__bad_profile_names_file_and_field(edit, message):
    assert re.search(message, _bad_profile(edit))
