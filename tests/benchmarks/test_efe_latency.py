"""benchmarks.efe_latency: the quick run writes the documented JSON (the learning step
included), pinned for the run only (not timing assertions)."""

import json
import os

import pytest

from benchmarks import efe_latency as bench


def test_quick_run__writes_the_documented_json(tmp_path):
    out = tmp_path / "efe.json"
    started = os.sched_getaffinity(0)
    assert bench.main(["--quick", "--json", str(out)]) == 0
    assert os.sched_getaffinity(0) == started  # pinned for the run only
    result = json.loads(out.read_text())
    assert set(result) >= {"machine", "cases", "ratios"}
    assert result["machine"]["cpu_count"] >= 1 and result["machine"]["x64"] is True
    assert result["machine"]["cpu_affinity"] == [min(started)]  # --cpus one, the default
    assert {c["impl"] for c in result["cases"]} == {"aifjax", "numpy", "pymdp", "floor"}
    for c in result["cases"]:
        assert isinstance(c["name"], str) and isinstance(c["batch"], int)
        assert c["us_per_call"] > 0
        assert c["us_per_decision"] == pytest.approx(c["us_per_call"] / c["batch"])
        assert 0 < c["us_per_call_min"] <= c["us_per_call"]
    names = {(c["impl"], c["name"]) for c in result["cases"]}
    # the shipped controllers; cases timing one computation in two implementations share a name
    for case in ("aif_reference", "aif_reference_every_step", "aif"):
        assert ("aifjax", case) in names
    assert ("numpy", "aif_reference") in names
    for depth in (1, 3):
        assert ("aifjax", f"categorical_step_depth{depth}") in names
        assert ("pymdp", f"categorical_step_depth{depth}") in names
    # quick mode runs batches 1 and 2: the batch-1 ratios are computed
    ratios = {(r["name"], r["baseline"], r["batch"]): r for r in result["ratios"]}
    assert ("categorical_step_depth3", "pymdp", 1) in ratios
    # the full agent step with learning of A and B, against pymdp's
    assert {("aifjax", "learning_step"), ("pymdp", "learning_step")} <= names
    assert ("learning_step", "pymdp", 1) in ratios
    r = ratios[("aif_reference", "numpy", 1)]
    by = {(c["impl"], c["name"], c["batch"]): c for c in result["cases"]}
    want = (
        by[("numpy", "aif_reference", 1)]["us_per_decision"]
        / by[("aifjax", "aif_reference", 1)]["us_per_decision"]
    )
    assert r["speedup"] == pytest.approx(want)
    assert r["met"] == (r["speedup"] >= r["target"])
    assert r["speedup_fastest"] > 0


def test_cpus__bad_spec_exits_and_keeps_the_affinity():
    started = os.sched_getaffinity(0)
    with pytest.raises(SystemExit, match="expected 'one', 'all'"):
        bench.main(["--quick", "--cpus", "first"])
    assert os.sched_getaffinity(0) == started
