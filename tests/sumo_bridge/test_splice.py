"""Route files spliced by part (sumo_bridge.splice): the demand parts experiment's variants."""

import xml.etree.ElementTree as ET

import pytest

from sumo_bridge.generate import route_xml
from sumo_bridge.scenario import load_scenario
from sumo_bridge.splice import PARTS, part_of, splice, vehicles


def _rows(text):
    root = ET.fromstring(text.encode())
    return [
        (v.get("id"), v.get("type"), v.get("route"), v.get("depart")) for v in root.iter("vehicle")
    ]


@pytest.fixture(scope="module")
def day(tmp_path_factory):
    path = tmp_path_factory.mktemp("splice") / "day.rou.xml"
    path.write_text(route_xml(load_scenario("paper")))
    return path


def test_splice__everything_is_the_donor_and_nothing_moves_the_rest(day, reference_dir):
    published = reference_dir / "sumo" / "intersection2.rou.xml"
    whole = _rows(splice(day, published, PARTS["everything"]))
    assert whole == [(v.get("id"), v.get("type"), v.get("route"), v.get("depart"))
                     for v in vehicles(published)]  # fmt: skip


def test_splice__buses_from_donor_rest_from_base(day, reference_dir):
    published = reference_dir / "sumo" / "intersection2.rou.xml"
    rows = _rows(splice(day, published, part_of("buses")))
    base, donor = _rows(day.read_text()), _rows(published.read_text())
    assert [r for r in rows if r[1] == "bus"] == [r for r in donor if r[1] == "bus"]
    assert [r for r in rows if r[1] != "bus"] == [r for r in base if r[1] != "bus"]
    departs = [float(r[3]) for r in rows]
    assert departs == sorted(departs) and len(rows) == 1859
    ns = _rows(splice(day, published, part_of("heavy_ns")))
    assert [r for r in ns if r[1] == "truck" and r[2] == "n_to_s"] == [
        r for r in donor if r[1] == "truck" and r[2] == "n_to_s"
    ]
    assert [r for r in ns if r[2] == "e_to_w" and r[1] != "car"] == [
        r for r in base if r[2] == "e_to_w" and r[1] != "car"
    ]


def test_part_of__unknown_part_is_named():
    with pytest.raises(ValueError, match="unknown demand part 'lorries'; known: everything"):
        part_of("lorries")
