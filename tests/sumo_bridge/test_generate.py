"""The generated `paper` scenario against the published SUMO files (../shared/reference/sumo/).

Heavy vehicles: the test is a two-sample Kolmogorov-Smirnov test (scipy.stats.ks_2samp) of the
generated against the published departure times per class (bus, truck) and axis (EW, NS), each at
alpha = 0.001 (the generator is seeded, so the outcome is fixed). Measured p-values: bus EW 0.0016,
bus NS 0.32, truck EW 0.059, truck NS 0.059. The published heavy departures are not proportional
to m(t) (pooled one-sample KS against m(t): p ~ 1e-9; they come later, in a dip-then-peak around
2100-2700 s that the car streams do not show), so this generator follows SPEC 2 ("irregular times
that follow m(t)") and is close to the published file only at this level.
"""

import collections
import dataclasses
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from sumo_bridge.generate import build_scenario, multiplier, route_xml, stream_departures
from sumo_bridge.scenario import load_scenario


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


@pytest.mark.parametrize("vtype", ["bus", "truck"])
@pytest.mark.parametrize("axis", [("e_to_w", "w_to_e"), ("n_to_s", "s_to_n")])
def test_build_scenario__heavy_departures_close_to_published(
    paper_files, reference_dir, vtype, axis
):
    def departs(path):
        return np.array([v[3] for v in _vehicles(path) if v[1] == vtype and v[2] in axis])

    gen = departs(paper_files.route_files[0])
    ref = departs(reference_dir / "sumo" / "intersection2.rou.xml")
    assert len(gen) == len(ref)
    assert stats.ks_2samp(gen, ref).pvalue > 0.001
    assert gen.min() >= 0 and gen.max() <= 3600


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
    bad = dataclasses.replace(sc, directions=(("north_in", "nowhere_in"), sc.directions[1]))
    with pytest.raises(ValueError, match=r"directions\.NS: edges \['nowhere_in'\]"):
        build_scenario(bad)
    bad = dataclasses.replace(sc, signal=dataclasses.replace(sc.signal, action_phases=(0, 7)))
    with pytest.raises(ValueError, match="action_phases"):
        build_scenario(bad)
    bad = dataclasses.replace(sc, signal=dataclasses.replace(sc.signal, tls_id="west"))
    with pytest.raises(ValueError, match="tls_id 'west'"):
        build_scenario(bad)
