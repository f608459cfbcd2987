"""RESCO's delay (RESCO.md 7) on hand-made tripinfo and route files, its trip-tag bug included."""

import numpy as np
import pytest

from sumo_bridge.delay import read_schedule, read_tripinfo, resco_metrics

TRIPINFO = """<tripinfos>
  <tripinfo id="a" depart="10.00" departDelay="2.00" timeLoss="5.00" duration="50.00"
            waitingTime="3.00" arrival="60.00"/>
  <tripinfo id="b" depart="30.00" departDelay="10.00" timeLoss="20.00" duration="70.00"
            waitingTime="9.00" arrival="-1"/>
</tripinfos>
"""


def _write(tmp_path, tag):
    (tmp_path / "t.xml").write_text(TRIPINFO)
    routes = f"""<routes>
  <{tag} id="a" depart="8.00" from="x" to="y"/>
  <{tag} id="b" depart="20.00" from="x" to="y"/>
  <{tag} id="c" depart="50.00" from="x" to="y"/>
  <{tag} id="d" depart="80.00" from="x" to="y"/>
</routes>
"""
    (tmp_path / "r.xml").write_text(routes)
    return read_tripinfo(tmp_path / "t.xml"), read_schedule([tmp_path / "r.xml"])


def test_resco_metrics__vehicles_scheduled_after_the_last_depart_count_until_the_end(tmp_path):
    trips, schedule = _write(tmp_path, "vehicle")
    got = resco_metrics(trips, schedule, begin=0.0, end=100.0)
    # T: 7 + 30; U (scheduled after s* = 20): c and d wait until 100
    assert got["delay_mean"] == pytest.approx((7 + 30 + 50 + 20) / 4)
    assert got["trip_time_mean"] == 60.0 and got["waiting_time_mean"] == 6.0
    assert got["throughput"] == 1.0 and got["departed"] == 2.0
    assert got["undeparted"] == 2.0 and got["resco_undeparted"] == 2.0


def test_resco_metrics__trip_tags_are_not_scanned_as_resco_does(tmp_path):
    trips, schedule = _write(tmp_path, "trip")
    got = resco_metrics(trips, schedule, begin=0.0, end=100.0)
    assert got["delay_mean"] == pytest.approx((7 + 30) / 2)
    assert got["resco_undeparted"] == 0.0 and got["undeparted"] == 2.0


def test_read_tripinfo__columns_in_file_order(tmp_path):
    trips, _ = _write(tmp_path, "vehicle")
    assert list(trips["id"]) == ["a", "b"]
    np.testing.assert_array_equal(trips["arrival"], [60.0, -1.0])
