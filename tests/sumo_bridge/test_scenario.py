"""Scenario configs: loading, disturbance sets, validation errors that name the field."""

import msgspec
import pytest

from sumo_bridge.config import read_toml
from sumo_bridge.scenario import (
    SCENARIO_DIR,
    GeneratedNetwork,
    NetworkFiles,
    ScenarioError,
    load_disturbances,
    load_scenario,
    parse_scenario,
)


def _paper_table() -> dict:
    return read_toml(SCENARIO_DIR / "paper.toml")


def test_load_scenario__paper_holds_spec_facts():
    sc = load_scenario("paper")
    assert isinstance(sc.network, GeneratedNetwork)
    assert sc.directions == (("north_in", "south_in"), ("east_in", "west_in"))
    assert sc.signal.action_phases == (0, 2) and sc.signal.start_phase == 2
    assert [p.state for p in sc.signal.program] == [
        "GGGrrrGGGrrr",
        "yyyrrryyyrrr",
        "rrrGGGrrrGGG",
        "rrryyyrrryyy",
    ]
    assert [p.duration for p in sc.signal.program] == [42, 3, 42, 3]
    assert sum(s.count for s in sc.demand.streams) == 1859
    assert sc.simulation.time_to_teleport == -1 and sc.simulation.decision_interval == 10
    assert sc.disturbances.name == "" and not sc.disturbances.accident


def test_load_scenario__reference_points_at_published_files(reference_dir):
    sc = load_scenario("reference")
    assert isinstance(sc.network, NetworkFiles)
    assert sc.network.net_file == str(reference_dir / "sumo" / "intersection2.net.xml")
    assert sc.demand is None


@pytest.mark.parametrize(
    ("name", "flags"),
    [
        ("S1", (False, False, False)),
        ("S2", (False, False, True)),
        ("S3", (True, False, True)),
        ("S4", (True, True, True)),
    ],
)
def test_load_disturbances__spec3_table(name, flags):
    sc = load_scenario("paper", name)
    d = sc.disturbances
    assert (d.weather, d.accident, d.occlusion) == flags
    assert (d.weather_start, d.weather_end, d.accident_arm_time) == (1500, 2000, 2000)
    assert sc.label == f"paper/{name}"
    # the disturbance set does not change the generated files
    assert sc.content_hash() == load_scenario("paper").content_hash()


def test_load_disturbances__unknown_set_is_named():
    with pytest.raises(ScenarioError, match="S9"):
        load_disturbances("S9")


def test_content_hash__changes_with_demand():
    sc = load_scenario("paper")
    demand = msgspec.structs.replace(sc.demand, seed=sc.demand.seed + 1)
    assert msgspec.structs.replace(sc, demand=demand).content_hash() != sc.content_hash()


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda t: t["network"]["edges"][0].update(lanes="two"), r"network\.edges\[0\]\.lanes"),
        (lambda t: t["network"]["edges"][1].update({"from": "nowhere"}), "unknown node"),
        (lambda t: t["network"]["connections"][0].update(from_lane=5), "from_lane"),
        (lambda t: t["signal"].update(action_phases=[0, 9]), r"signal\.action_phases"),
        (lambda t: t["directions"].update(EW=["north_in"]), "directions"),
        (lambda t: t["demand"]["streams"][0].update(route="x_to_y"), r"streams\[0\]\.route"),
        (lambda t: t["demand"]["knots"].append([100, 1.0]), r"knots\[7\]"),
        (lambda t: t["disturbances"].update(weather="yes"), r"disturbances\.weather"),
        (lambda t: t["disturbances"].update(rain=True), "unknown field `rain`"),
        (lambda t: t.pop("demand"), "demand"),
        (lambda t: t.update(extra=1), "unknown field `extra`"),
        (lambda t: t["network"].update(kind="nope"), r"network\.kind: Invalid value 'nope'"),
        (lambda t: t["simulation"].update(decision_interval=0), r"simulation\.decision_interval"),
        (lambda t: t["signal"].update(action_phases=[0, -1]), r"signal\.action_phases\[1\]"),
    ],
)
def test_parse_scenario__bad_field_is_named(mutate, field):
    table = _paper_table()
    mutate(table)
    with pytest.raises(ScenarioError, match=field):
        parse_scenario(table, "paper.toml")


def test_parse_scenario__missing_user_file_is_named(tmp_path):
    table = {
        "name": "mine",
        "network": {"kind": "files", "net_file": str(tmp_path / "nope.net.xml"), "route_files": []},
    }
    with pytest.raises(ScenarioError, match="route_files"):
        parse_scenario(table)
    table["network"]["route_files"] = [str(tmp_path / "r.rou.xml")]
    with pytest.raises(ScenarioError, match=r"network\.net_file: file not found"):
        parse_scenario(table)


def test_load_scenario__unknown_name_lists_known():
    with pytest.raises(ScenarioError, match="paper"):
        load_scenario("no_such_scenario")


def test_parse_scenario__a_users_net_is_checked_when_loaded(tmp_path):
    table = read_toml(SCENARIO_DIR / "reference.toml")
    net, routes = tmp_path / "bad.net.xml", tmp_path / "r.rou.xml"
    net.write_text("<net>\n<edge")
    routes.write_text("<routes/>\n")
    table["network"] = {"kind": "files", "net_file": str(net), "route_files": [str(routes)]}
    with pytest.raises(ScenarioError, match=r"^mine: network\.net_file: .*not well-formed XML"):
        parse_scenario(table, "mine")
    net.write_text('<net><edge id="x"/></net>\n')
    with pytest.raises(ScenarioError, match=r"^mine: .*directions\.NS: edges .* not in the net"):
        parse_scenario(table, "mine")
