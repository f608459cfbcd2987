"""The report's network sections: per-map tables, paired comparisons against max_pressure and
IDQN, the AIF goal lines and decision throughput, from a runs table."""

from types import SimpleNamespace

import numpy as np
import pandas as pd

from closedloop.report import goal_lines, paired_against, summarise_maps, write_report

# mean delay per (map, controller): aif_net beats max_pressure on cologne1 and ingolstadt7 only
DELAYS = {
    ("cologne1", "max_pressure"): 30.0,
    ("cologne1", "aif_net"): 25.0,
    ("cologne1", "idqn"): 20.0,
    ("ingolstadt7", "max_pressure"): 45.0,
    ("ingolstadt7", "aif_net"): 40.0,
    ("cologne8", "max_pressure"): 30.0,
    ("cologne8", "aif_net"): 33.0,
    ("grid4x4", "max_pressure"): 50.0,
    ("grid4x4", "aif_net"): 10.0,  # not a real-world map: not counted
}


def _runs(seeds=(1, 2, 3)):
    rows = []
    for (m, c), delay in DELAYS.items():
        for s in seeds:
            rows.append(
                dict(
                    map=m,
                    scenario=0,
                    controller=c,
                    seed=s,
                    status="ok",
                    error="",
                    delay_mean=delay + 0.1 * s,
                    trip_time_mean=100.0,
                    waiting_time_mean=5.0,
                    throughput=900,
                    switches=80,
                    decide_s=0.5,
                    light_decisions=360,
                    sumo_version="1.25.0",
                )
            )
    return pd.DataFrame(rows)


def test_summarise__decision_rate_is_decisions_over_seconds():
    summary = summarise_maps(_runs())
    assert np.allclose(summary["decisions_per_s"], 720.0)


def test_goal_lines__count_real_maps_below_max_pressure_and_compare_with_idqn():
    lines = goal_lines(summarise_maps(_runs()))
    assert "- S0 aif_net: below max_pressure's mean delay on 2 of 3 real-world maps" in lines[0]
    assert "cologne1, ingolstadt7" in lines[0]
    assert lines[1] == "- S0 aif_net against idqn's mean delay: cologne1 +24.8 %"  # 25.2 / 20.2


def test_paired_against__against_idqn_only_where_it_ran():
    table = paired_against(_runs(), "idqn")
    rows = [line for line in table.splitlines() if line.startswith("| cologne")]
    assert [r.split(" | ")[2] for r in rows] == ["aif_net", "max_pressure"]
    assert "+5.00" in rows[0]  # aif_net - idqn on cologne1, every seed


def test_write_report__map_sections_for_runs_on_maps(tmp_path):
    cfg = SimpleNamespace(name="t", scenarios=(0,), controllers=("aif_net",), seeds=(1, 2, 3))
    text = write_report(_runs(), pd.DataFrame(), tmp_path, cfg).read_text()
    assert "## Paired differences against max_pressure" in text
    assert "## Paired differences against idqn" in text
    assert "## Active inference against the baselines" in text
    assert "| 720 |" in text  # the decisions/s column
