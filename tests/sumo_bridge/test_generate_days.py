"""A day per run seed and the heavy vehicles' shared modulation (sumo_bridge.generate)."""

import xml.etree.ElementTree as ET
from pathlib import Path

import msgspec
import numpy as np
import pytest

from sumo_bridge import heavy
from sumo_bridge.generate import (
    build_scenario,
    day_files,
    day_seed,
    modulation,
    route_xml,
    stream_departures,
)
from sumo_bridge.scenario import Demand, Modulation, Profile, Stream, load_scenario

EDGES = tuple(float(e) for e in np.linspace(0, 3600, 11))
PROFILE = Profile("p", EDGES, (2.0, 6.0, 7.0, 10.0, 7.0, 10.0, 7.0, 12.0, 7.0, 4.0), 1.0)


FLAT = Profile("flat", EDGES, (1.0,) * 10, 1.0)


def _demand(seed=1, mod=None, days="fixed", profile=PROFILE):
    streams = tuple(Stream("r", "bus", 400, 1, profile=profile) for _ in range(8))
    return Demand(3600.0, ((0.0, 1.0),), 2, seed, (), streams, mod, days)


def _cross_pairs(demand, w):
    """Mean number of other streams' departures within +-w s of a departure."""
    t = [np.sort(stream_departures(demand, s, i)) for i, s in enumerate(demand.streams)]
    hits = sum(
        (np.searchsorted(b, a + w) - np.searchsorted(b, a - w)).sum()
        for i, a in enumerate(t)
        for j, b in enumerate(t)
        if i != j
    )
    return hits / sum(len(a) for a in t)


def test_modulation__unit_mean_shared_factor_per_seed():
    d = _demand(mod=Modulation(0.4, 90.0))
    grid, f = modulation(d)
    assert grid[0] == 0 and grid[-1] == 3600 and np.all(f > 0)
    assert np.log(f).std() == pytest.approx(0.4, rel=0.3)  # one day: a rough check
    np.testing.assert_array_equal(modulation(d)[1], f)  # from the demand seed alone
    assert not np.array_equal(modulation(_demand(2, Modulation(0.4, 90.0)))[1], f)


def test_stream_departures__modulation_bunches_streams_and_sigma0_is_none():
    plain, zero = _demand(profile=FLAT), _demand(mod=Modulation(0.0, 90.0), profile=FLAT)
    for i, s in enumerate(plain.streams):
        np.testing.assert_array_equal(stream_departures(plain, s, i), stream_departures(zero, s, i))
    # independent streams: within +-30 s about 2 w (n / T) (7 others) of them; shared: more
    base = _cross_pairs(plain, 30.0)
    assert base == pytest.approx(7 * 400 * 60 / 3600, rel=0.1)
    assert _cross_pairs(_demand(mod=Modulation(0.5, 90.0), profile=FLAT), 30.0) > 1.1 * base


def test_day_seed__fixed_or_per_run_seed():
    assert day_seed(_demand(seed=7), 3) == 7
    assert day_seed(_demand(seed=7, days="per_seed"), 3) == 10
    assert day_seed(_demand(seed=7, days="per_seed"), 0) == 7
    assert day_seed(None, 3) is None


def test_day_files__a_route_file_per_run_seed(tmp_path):
    fixed = load_scenario("paper")
    files = build_scenario(fixed, tmp_path)
    assert day_files(fixed, files, 5) == files
    per_seed = fixed.replace(demand=msgspec.structs.replace(fixed.demand, days="per_seed"))
    one, two = day_files(per_seed, files, 1), day_files(per_seed, files, 2)
    assert one.net_file == files.net_file and one.route_files != two.route_files
    seed = fixed.demand.seed + 1
    day = fixed.replace(demand=msgspec.structs.replace(fixed.demand, seed=seed))
    assert Path(one.route_files[0]).read_text() == route_xml(day)
    ids = [len(list(ET.parse(f.route_files[0]).getroot().iter("vehicle"))) for f in (one, two)]
    assert ids == [1859, 1859]
    assert day_files(per_seed, files, 1) == one  # made once


def test_generated_days__heavy_streams_pass_ks_against_published(reference_dir):
    """Over 20 days (demand seeds 1-20) at most 10 % of the 160 per-stream KS tests reject at
    0.05: the fitted generator's days, not only its fixed one, look like the published file."""
    routes = reference_dir / "sumo" / "intersection2.rou.xml"
    paper = load_scenario("paper")
    p = [v for d in range(1, 21) for v in heavy.ks_pvalues(heavy.day(paper, d), routes).values()]
    assert len(p) == 160 and np.mean(np.array(p) < 0.05) <= 0.10
