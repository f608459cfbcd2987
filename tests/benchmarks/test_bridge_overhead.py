"""The bridge_overhead entry point runs end to end and reports what it promises (not a timing)."""

import json
import re

import pytest

from benchmarks import bridge_overhead


def test_bridge_overhead__prints_ratio_last_and_writes_json(tmp_path, capsys):
    path = tmp_path / "overhead.json"
    out = bridge_overhead.main(["--seeds", "2", "--repeats", "1", "--json", str(path)])
    lines = capsys.readouterr().out.strip().splitlines()
    match = re.fullmatch(r"overhead: (\d+\.\d+)", lines[-1])
    assert match is not None
    data = json.loads(path.read_text())
    assert {"bare_s", "bridge_s", "ratio"} <= data.keys()
    assert data["ratio"] == data["bridge_s"] / data["bare_s"] == out["ratio"]
    assert float(match.group(1)) == round(data["ratio"], 3)
    assert data["bare_s"] > 0 and data["bridge_s"] > 0
    assert data["sumo_version"] == "1.25.0" and data["workers"] == 2 and data["seeds"] == 2
    assert data["ticks"] > 700  # two full runs of 363-365 decision ticks


def test_bridge_overhead__floors_in_their_own_bare_pool(tmp_path, capsys):
    path = tmp_path / "overhead.json"
    argv = ["--seeds", "2", "--repeats", "1", "--floor", "--bare-workers", "1"]
    out = bridge_overhead.main([*argv, "--json", str(path)])
    lines = capsys.readouterr().out.strip().splitlines()
    assert re.fullmatch(r"overhead: \d+\.\d+", lines[-1])
    relay = re.fullmatch(r"floor: (\d+\.\d+)", lines[-4])
    echo = re.fullmatch(r"echo floor: (\d+\.\d+)", lines[-2])
    assert relay is not None and echo is not None
    data = json.loads(path.read_text())
    assert data["floor_ratio"] == data["relay_s"] / data["bare_s"] == out["floor_ratio"]
    assert float(relay.group(1)) == round(data["floor_ratio"], 3)
    assert data["echo_floor_ratio"] == data["echo_s"] / data["bare_s"] == out["echo_floor_ratio"]
    assert float(echo.group(1)) == round(data["echo_floor_ratio"], 3)
    assert data["bare_workers"] == 1 and data["workers"] == 2
    assert f"{data['ticks']} round trips" in lines[-5]
    assert f"{data['ticks']} records answered" in lines[-3]


def test_bridge_overhead__rejects_a_zero_count(capsys):
    with pytest.raises(SystemExit):
        bridge_overhead.main(["--seeds", "0"])
    assert "--seeds must be >= 1, got 0" in capsys.readouterr().err


def test_bridge_overhead__a_network_scenario_with_its_floors(tmp_path, capsys, resco_dir):
    path = tmp_path / "overhead.json"
    argv = ["--scenario", "resco/cologne1", "--seeds", "1", "--workers", "1", "--repeats", "1"]
    out = bridge_overhead.main([*argv, "--floor", "--json", str(path)])
    lines = capsys.readouterr().out.strip().splitlines()
    assert re.fullmatch(r"overhead: \d+\.\d+", lines[-1])
    assert "scenario cologne1 (1 lights)" in lines[0]
    data = json.loads(path.read_text())
    assert data["ratio"] == out["ratio"] and data["lights"] == 1
    assert data["ticks"] == 361  # the observation at begin, then 360 decisions
    assert data["round_trips"] == 360 and "360 round trips" in lines[-5]
