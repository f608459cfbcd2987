"""Trip-level truth from SUMO's outputs, on hand-written files (the pool tests read real ones)."""

import numpy as np
import pytest

from sumo_bridge.delay import read_tripinfo
from sumo_bridge.truth import read_net_truth, read_truth

_TRIP = (
    '<tripinfo id="{id}" depart="0.00" departLane="e_0" departPos="5.10" departSpeed="0.00" '
    'departDelay="{delay}" arrival="{arrival}" arrivalLane="f_0" arrivalPos="200.00" '
    'arrivalSpeed="13.00" duration="30.00" routeLength="400.00" waitingTime="{wait}" '
    'waitingCount="1" stopTime="0.00" timeLoss="{loss}" rerouteNo="0" devices="tripinfo_{id} '
    'emissions_{id}" vType="car" speedFactor="1.00" vaporized="">\n'
    '        <emissions CO_abs="1.0" CO2_abs="{co2}" HC_abs="0.1" PMx_abs="0.0"/>\n'
    "    </tripinfo>\n"
)
_STATISTICS = """<statistics>
    <vehicles loaded="3" inserted="2" running="1" waiting="1"/>
    <teleports total="2" jam="0" yield="1" wrongLane="1"/>
    <safety collisions="1" emergencyStops="0"/>
</statistics>
"""


def _write(folder, trips, with_emissions=True):
    body = "".join(_TRIP.format(**t) for t in trips)
    if not with_emissions:
        body = body.replace('<emissions CO_abs="1.0"', '<other CO_abs="1.0"', 1)
    (folder / "tripinfo.xml").write_text(
        f'<?xml version="1.0"?>\n<tripinfos>\n{body}</tripinfos>\n'
    )
    (folder / "statistics.xml").write_text(_STATISTICS)


_TRIPS = [
    {
        "id": "a",
        "delay": "0.50",
        "arrival": "30.00",
        "wait": "5.00",
        "loss": "8.00",
        "co2": "100.5",
    },
    {"id": "b", "delay": "1.50", "arrival": "-1", "wait": "7.00", "loss": "2.00", "co2": "50.25"},
]


def test_read_truth__sums_and_means_over_the_trips(tmp_path):
    _write(tmp_path, _TRIPS)
    truth = read_truth(str(tmp_path))
    assert truth["trips"] == 2 and truth["arrived"] == 1  # arrival -1: not arrived
    assert truth["tripinfo_waiting_time_sum"] == 12.0 and truth["tripinfo_waiting_time_mean"] == 6.0
    assert truth["tripinfo_time_loss_sum"] == 10.0 and truth["tripinfo_depart_delay_mean"] == 1.0
    assert truth["co2_integrated_mg"] == 150.75
    assert (truth["loaded"], truth["inserted"], truth["running_at_end"]) == (3, 2, 1)
    assert truth["waiting_at_end"] == 1 and truth["collisions"] == 1
    assert (truth["teleports"], truth["teleports_yield"], truth["teleports_wrong_lane"]) == (
        2,
        1,
        1,
    )


def test_read_truth__a_trip_without_emissions_is_refused(tmp_path):
    _write(tmp_path, _TRIPS, with_emissions=False)
    with pytest.raises(RuntimeError, match="2 trips but 1 complete records"):
        read_truth(str(tmp_path))


def test_read_net_truth__the_truth_and_the_trips_as_delay_reads_them(tmp_path):
    trips = [*_TRIPS, {**_TRIPS[0], "id": "c&amp;d"}]
    _write(tmp_path, trips)
    truth, columns = read_net_truth(str(tmp_path))
    assert truth == read_truth(str(tmp_path))
    expected = read_tripinfo(tmp_path / "tripinfo.xml")
    assert columns.keys() == expected.keys()
    for key, value in expected.items():
        np.testing.assert_array_equal(columns[key], value, err_msg=key)
    assert list(columns["id"]) == ["a", "b", "c&d"]
