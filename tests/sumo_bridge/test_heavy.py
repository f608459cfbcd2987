"""The heavy-vehicle profile fit (sumo_bridge.heavy): histogram profiles, the gap shape recovered
from synthetic streams of known shape, and the TOML block written in place."""

import shutil

import msgspec
import numpy as np
import pytest

from sumo_bridge import heavy
from sumo_bridge.generate import stream_departures
from sumo_bridge.scenario import SCENARIO_DIR, Demand, Profile, Stream, load_scenario

EDGES = heavy.bin_edges(3600.0, 360.0)


def _synthetic(shape, counts, seed):
    weights = (1.0, 3.0, 5.0, 2.0, 4.0, 6.0, 3.0, 5.0, 2.0, 1.0)
    out = []
    for j, n in enumerate(counts):
        p = Profile("p", EDGES, weights, shape)
        demand = Demand(3600.0, ((0.0, 1.0),), 2, seed, (), ())
        out.append(np.round(stream_departures(demand, Stream("r", "bus", n, 1, profile=p), j), 2))
    return out


def test_bin_edges__cover_end():
    assert heavy.bin_edges(3600.0, 360.0) == tuple(float(e) for e in range(0, 3601, 360))
    assert heavy.bin_edges(1000.0, 360.0) == (0.0, 360.0, 720.0, 1000.0)


def test_histogram_profile__counts_per_bin():
    p = heavy.histogram_profile("x", np.array([0.0, 10.0, 400.0, 3599.0]), EDGES, 2.0)
    assert p.weights == (2.0, 1.0) + (0.0,) * 7 + (1.0,)
    assert p.shape == 2.0 and p.edges == EDGES


@pytest.mark.parametrize("shape", [1.0, 3.0])
def test_fit_shape__recovers_known_shape(shape):
    samples = _synthetic(shape, [72, 72, 46, 46, 46, 46, 32, 32] * 3, seed=11)
    k = heavy.fit_shape(samples, EDGES, replicates=40, seed=1)
    assert k == pytest.approx(shape, rel=0.2)


def test_log_spacing_stat__rises_with_regularity():
    stat = [heavy.log_spacing_stat(_synthetic(k, [60] * 8, seed=5), EDGES) for k in (0.5, 1, 3)]
    assert stat[0] < stat[1] < stat[2] < 0  # Jensen: mean log of unit-mean spacings is < 0


def test_fit_profiles__published_counts_and_shape(reference_dir):
    routes = reference_dir / "sumo" / "intersection2.rou.xml"
    scenario = heavy.load_without_profiles(SCENARIO_DIR / "paper.toml")
    fit = heavy.fit_profiles(scenario, routes, 360.0, replicates=20)  # a shape per route
    published = heavy.route_departures(routes)
    assert len(fit.profiles) == 8
    for i, p in fit.profiles.items():
        s = scenario.demand.streams[i]
        t = published[(s.route, s.vtype)]
        assert p.weights == tuple(float(c) for c in np.histogram(t, np.asarray(EDGES))[0])
        assert p.name == f"{s.vtype}_{s.route}"
        assert p.shape == fit.shapes[s.route]
    # the published n_to_s heavy vehicles are far more regular than w_to_e's (about Poisson)
    assert set(fit.shapes) == {"e_to_w", "w_to_e", "n_to_s", "s_to_n"}
    assert fit.shapes["n_to_s"] > 2.5 and fit.shapes["w_to_e"] < 1.4
    with pytest.raises(ValueError, match="shape pool 'lane'"):
        heavy.fit_profiles(scenario, routes, 360.0, replicates=2, pool="lane")
    bad = msgspec.structs.replace(
        scenario,
        demand=msgspec.structs.replace(
            scenario.demand,
            streams=tuple(
                msgspec.structs.replace(s, count=s.count + 1) if s.vtype == "truck" else s
                for s in scenario.demand.streams
            ),
        ),
    )
    with pytest.raises(ValueError, match=r"46 vehicles of route 'e_to_w' and type 'truck'"):
        heavy.fit_profiles(bad, routes, 360.0, replicates=2)


def test_write_profiles__replaces_block_only(tmp_path, reference_dir):
    path = tmp_path / "paper.toml"
    shutil.copy(SCENARIO_DIR / "paper.toml", path)
    before = path.read_text()
    scenario = heavy.load_without_profiles(path)
    profiles = {
        i: Profile(heavy.profile_name(s), (0.0, 1800.0, 3600.0), (1.0, 2.0), 2.5)
        for i, s in heavy.irregular_streams(scenario.demand)
    }
    heavy.write_profiles(path, heavy.Fit(profiles, {"all": 2.5}, 1800.0, "all"))
    after = path.read_text()
    head = before[: before.index(heavy.BEGIN_MARK)]
    tail = before[before.index(heavy.END_MARK) :].split("\n", 1)[1]
    assert after.startswith(head) and after.endswith(tail)
    loaded = load_scenario(path)
    assert {s.profile for s in loaded.demand.streams if s.profile} == set(profiles.values())
    path.write_text(head + tail)
    with pytest.raises(ValueError, match="needs one block"):
        heavy.write_profiles(path, heavy.Fit(profiles, {"all": 2.5}, 1800.0, "all"))


def test_ks_pvalues__generated_paper_against_published(reference_dir):
    routes = reference_dir / "sumo" / "intersection2.rou.xml"
    p = heavy.ks_pvalues(load_scenario("paper"), routes)
    assert len(p) == 8 and min(p.values()) > 0.05
    before = heavy.ks_pvalues(heavy.load_without_profiles(SCENARIO_DIR / "paper.toml"), routes)
    assert before[("e_to_w", "bus")] < 0.05  # in proportion to m(t): rejected
