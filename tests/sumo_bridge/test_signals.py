"""Signal plans: RESCO's greens and yellows derived from each map's own programs, and the lane
incidence of RESCO's phase pairs."""

import numpy as np
import pytest

from sumo_bridge.signals import (
    NetLight,
    SignalError,
    net_plan,
    read_net_lights,
    resco_greens,
    resco_plan,
    yellow_table,
)
from tests.conftest import RESCO_MAPS

MAPS = RESCO_MAPS


@pytest.fixture(scope="module")
def table(resco_table):
    return resco_table


@pytest.mark.parametrize("name", MAPS)
def test_net_plan__greens_and_yellows_match_rescos_table_on_every_map(name, table, resco_dir):
    m = table["maps"][name]
    lights = read_net_lights(resco_dir / name / f"{name}.net.xml")
    assert set(lights) == set(m["lights_in_order"])  # every tlLogic is controlled
    for tls in m["lights_in_order"]:
        sig = m["signals"][tls]
        plan = net_plan(lights[tls], m["begin"])
        assert list(plan.greens) == [g["state"] for g in sig["greens"]]
        assert list(plan.yellow_states) == [y["state"] for y in sig["yellows"]]
        for y in sig["yellows"]:
            assert plan.yellows[y["from"]][y["to"]] == y["program_index"]
        assert set(plan.lanes) == set(sig["controlled_link_in_lanes"])


def test_resco_greens__the_phase_at_begin_decides_the_order():
    phases = (("rrrr", 1.0), ("rGgG", 20.0), ("ryyy", 3.0), ("rGGr", 30.0), ("ryyr", 3.0),
              ("Grrr", 26.0), ("yrrr", 3.0))  # fmt: skip
    assert resco_greens(phases, 57600) == ["Grrr", "rGgG", "rGGr"]  # 57600 mod 86 = 66: "Grrr"
    assert resco_greens(phases, 0) == ["rGgG", "rGGr", "Grrr"]


def test_yellow_table__yellow_only_where_a_green_link_turns_red():
    table, states = yellow_table(["GGr", "rGG", "GGG"])
    assert states == ("yGr", "rGy", "GGy", "yGG")  # program indices 3, 4, 5, 6
    assert table == ((-1, 3, -1), (4, -1, -1), (5, 6, -1))  # 0 -> 2 and 1 -> 2: direct


def test_resco_plan__pairs_count_each_movements_lanes(table):
    m = table["maps"]["cologne1"]
    plan = resco_plan(m, "GS_cluster_357187_359543", table["movements"])
    lanes = list(plan.lanes)
    # action 0 = pair 0 = S-S + N-N
    expected = np.zeros(len(lanes), int)
    for lane in ("27115123#3_1", "27115123#3_0", "23429231#1_0", "23429231#1_1"):
        expected[lanes.index(lane)] += 1
    np.testing.assert_array_equal(plan.inbound[0], expected)
    assert plan.choosable.all() and plan.outbound.shape == (4, 0)


def test_resco_plan__valid_acts_and_outbound_owners(table):
    m = table["maps"]["ingolstadt21"]
    plan = resco_plan(m, "243641585", table["movements"])
    lanes = list(plan.lanes)
    # action 0 = pair 2 = S-S + S-E: lane _2 is in both movements, _1 in S-S only
    assert plan.inbound[0, lanes.index("23166741#5_2")] == 2
    assert plan.inbound[0, lanes.index("23166741#5_1")] == 1
    # S-E leaves eastwards, into lanes that gneJ257 (downstream E) observes
    k = list(plan.out_lanes).index("-174800513_1")
    assert plan.outbound[0, k] == 1 and plan.out_owner[k] == "gneJ257"
    unreachable = resco_plan(table["maps"]["cologne8"], "247379907", table["movements"])
    np.testing.assert_array_equal(unreachable.choosable, [True, True, True, False])


def test_net_plan__a_program_without_green_is_an_error():
    light = NetLight("t", (("rrrr", 30.0), ("yyyy", 3.0)), ((0, "a_0", "b_0"),))
    with pytest.raises(SignalError, match="light 't': its program shows no green"):
        net_plan(light, 0.0)
