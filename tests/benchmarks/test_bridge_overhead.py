"""The bridge_overhead entry point runs end to end and reports what it promises (not a timing)."""

import json
import re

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
