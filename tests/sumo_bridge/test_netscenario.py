"""Network scenarios: the eight RESCO maps' TOMLs, a user's own network, and the errors that bad
input gives before any run (no SUMO here)."""

import re
from pathlib import Path

import msgspec
import pytest

from sumo_bridge import ScenarioError, load_scenario, signal_plans, user_network
from sumo_bridge.config import read_toml
from sumo_bridge.scenario import SCENARIO_DIR, Disturbances, load_disturbances, parse_scenario
from tests.conftest import RESCO_MAPS

MAPS = RESCO_MAPS


@pytest.fixture(scope="module")
def table(resco_table):
    return resco_table


def _routes(path: Path) -> bytes:
    return re.sub(rb'\s+|color="[^"]*"', b"", path.read_bytes())


@pytest.mark.parametrize("name", MAPS)
def test_resco_map__protocol_and_plans_as_resco_md_tables(name, table, resco_dir):
    sc = load_scenario(f"resco/{name}", "S0")
    m = table["maps"][name]
    assert sc.is_network and sc.signal is None and sc.label == f"{name}/S0"
    sim = sc.simulation
    assert (sim.begin, sim.end) == (m["begin"], m["end"])
    assert sim.decision_interval == m["decision_step_s"]
    assert (sim.end - sim.begin) / sim.decision_interval == m["decisions_per_episode"]
    assert sc.signals.yellow_s == m["yellow_s"] and sc.signals.greens == "resco"
    # the installed sumo-rl wheel's files (its Ingolstadt nets with RESCO's phases restored) are
    # RESCO's (../shared/resco): the nets byte for byte, the routes but for white space and colours
    net = Path(sc.network.net_file).read_bytes()
    assert net == (resco_dir / name / f"{name}.net.xml").read_bytes()
    for route in sc.network.route_files:
        assert "sumo_rl/nets/RESCO" in route
        mine, resco = (_routes(p) for p in (Path(route), resco_dir / name / Path(route).name))
        assert mine == resco
    plans = signal_plans(sc)
    assert [p.tls_id for p in plans] == m["lights_in_order"]  # ingolstadt7: its config order
    for p in plans:
        assert list(p.greens) == [g["state"] for g in m["signals"][p.tls_id]["greens"]]
        assert list(p.lanes) == m["signals"][p.tls_id]["lanes"]
    d = sc.disturbances
    assert d.accident_edge == "busiest" and not d.noise and not (d.weather or d.accident)


def test_disturbances__s0_is_clean_and_s1_to_s4_keep_their_content():
    s0 = load_disturbances("S0")
    assert (s0.weather, s0.accident, s0.occlusion, s0.noise) == (False, False, False, False)
    for name in ("S1", "S2", "S3", "S4"):
        d = load_disturbances(name)
        assert d.noise  # the sensor stays on
        fields = {k: v for k, v in msgspec.structs.asdict(d).items() if k != "noise"}
        base = msgspec.structs.asdict(Disturbances())
        assert fields.keys() == {k for k in base if k != "noise"}
    s4 = load_scenario("resco/cologne8", "S4").disturbances
    assert s4.accident and s4.weather and s4.accident_edge == "busiest"  # the map's edge kept


def test_content_hash__a_network_protocol_is_part_of_it():
    sc = load_scenario("resco/cologne8")
    other = msgspec.structs.replace(sc.signals, yellow_s=2)
    assert msgspec.structs.replace(sc, signals=other).content_hash() != sc.content_hash()
    assert load_scenario("resco/cologne8", "S4").content_hash() == sc.content_hash()


def test_user_network__defaults_derived_from_the_net(resco_dir):
    d = resco_dir / "cologne3"
    sc = user_network(d / "cologne3.net.xml", d / "cologne3.rou.xml")
    assert sc.name == "user" and sc.signals.greens == "derived" and sc.signals.controlled == ()
    sim = sc.simulation
    assert (sim.begin, sim.end, sim.decision_interval) == (0, 3600, 10)
    plans = signal_plans(sc)
    ids = [p.tls_id for p in plans]
    assert ids == sorted(ids, key=str.encode) and len(ids) == 3


def test_user_network__a_protocol_file_lists_lights_and_greens(resco_dir, tmp_path):
    d = resco_dir / "cologne8"
    protocol = tmp_path / "protocol.toml"
    protocol.write_text(
        '[simulation]\nbegin = 25200\nend = 25800\n'
        '[signals]\ncontrolled = ["32319828", "252017285"]\nyellow_s = 2\n'
        '[signals.greens]\n"32319828" = ["GGggGGgg", "rrGGrrGG"]\n'
    )  # fmt: skip
    sc = user_network(d / "cologne8.net.xml", [d / "cologne8.rou.xml"], protocol)
    a, b = signal_plans(sc)
    assert (a.tls_id, b.tls_id) == ("32319828", "252017285")
    # 0 -> 1 turns links 0, 1, 4, 5 red (a yellow); 1 -> 0 turns none red (a direct switch)
    assert a.greens == ("GGggGGgg", "rrGGrrGG") and a.yellows == ((-1, 2), (-1, -1))
    assert a.yellow_states == ("yyggyygg",)
    assert b.greens == ("rrrrGGggrrrrGGgg", "GGggrrrrGGggrrrr")  # derived from its program


def _protocol(tmp_path, text):
    path = tmp_path / "protocol.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('[signals]\ncontrolled = ["nope"]\n',
         r"signals\.controlled\[0\]: no traffic light 'nope'"),
        ('[signals.greens]\n"32319828" = ["GGgg"]\n',
         r"signals\.greens\.32319828\[0\]: state 'GGgg' has 4 signals; light '32319828' has 8"),
        ('[signals.greens]\n"32319828" = ["rrrrrrrr"]\n', "shows no green"),
        ('[signals.greens]\n"32319828" = ["GGyyGGyy"]\n', "is not a green state"),
        ('[signals]\ncontrolled = ["252017285"]\n[signals.greens]\n"32319828" = ["GGggGGgg"]\n',
         "is not controlled"),
        ("[signals]\nyellow_s = 10\n", r"signals\.yellow_s: 10 s must be shorter"),
        ('[signals]\ngreens = "resco"\n', r"signals\.resco_map: greens = \"resco\" needs"),
        ('[signals]\ngreens = "resco"\nresco_map = "paris"\n', "'paris' is not in"),
        ('[signals]\ngreens = "resco"\nresco_map = "cologne1"\n',
         r"the table's light 'GS_cluster_357187_359543' \(cologne1\) is not in"),
        ('[signals]\ngreens = "resco"\nresco_map = "cologne1"\ncontrolled = ["32319828"]\n',
         "the table has no light '32319828'"),
        ('[disturbances]\naccident_edge = "nowhere"\n', r"accident_edge: edge 'nowhere'"),
        ("[signal]\ntls_id = 'x'\n", r"signal: a signal protocol holds"),
        ("[signals]\nyellow = 3\n", "unknown field `yellow`"),
    ],
)  # fmt: skip
def test_user_network__bad_protocol_is_named_before_any_run(resco_dir, tmp_path, text, match):
    d = resco_dir / "cologne8"
    with pytest.raises(ScenarioError, match=match):
        user_network(d / "cologne8.net.xml", d / "cologne8.rou.xml", _protocol(tmp_path, text))


def test_user_network__routes_of_another_net_are_refused(resco_dir):
    with pytest.raises(ScenarioError, match=r"network\.route_files\[0\]: .* edges that are not in"):
        user_network(resco_dir / "cologne8" / "cologne8.net.xml",
                     resco_dir / "cologne1" / "cologne1.rou.xml")  # fmt: skip


def test_user_network__missing_files_are_named(resco_dir, tmp_path):
    with pytest.raises(ScenarioError, match=r"network\.route_files\[0\]: file not found"):
        user_network(resco_dir / "cologne8" / "cologne8.net.xml", tmp_path / "none.rou.xml")
    d = resco_dir / "cologne8"
    with pytest.raises(ScenarioError, match=r"none\.toml: signal protocol file not found"):
        user_network(d / "cologne8.net.xml", d / "cologne8.rou.xml", tmp_path / "none.toml")


def test_parse_scenario__a_network_scenario_takes_no_junction_tables():
    table = read_toml(SCENARIO_DIR / "resco" / "cologne1.toml")
    table["directions"] = {"NS": ["a"], "EW": ["b"]}
    with pytest.raises(ScenarioError, match=r"directions: a network scenario's \[signals\]"):
        parse_scenario(table, "cologne1.toml")
    del table["directions"], table["signals"]
    with pytest.raises(ScenarioError, match="signal: missing: a junction needs"):
        parse_scenario(table, "cologne1.toml")
