"""benchmarks.efe_latency: the quick run (the pymdp-example steps at batch 1) writes the
documented JSON, pinned for the run only; the ratios follow from the cases (not timing
assertions)."""

import json
import os

import pytest

from benchmarks import efe_latency as bench
from perf import efe


def test_quick_run__writes_the_documented_json(tmp_path):
    out = tmp_path / "efe.json"
    started = os.sched_getaffinity(0)
    assert bench.main(["--quick", "--json", str(out)]) == 0
    assert os.sched_getaffinity(0) == started  # pinned for the run only
    result = json.loads(out.read_text())
    assert set(result) >= {"machine", "cases", "ratios"}
    assert result["machine"]["cpu_count"] >= 1 and result["machine"]["x64"] is True
    assert result["machine"]["cpu_affinity"] == [min(started)]  # --cpus one, the default
    names = {(c["impl"], c["name"], c["batch"]) for c in result["cases"]}
    assert names == {
        (impl, f"{example}_step", 1)
        for impl in ("aifjax", "pymdp")
        for example in ("tmaze", "grid_world")
    }
    for c in result["cases"]:
        assert c["us_per_call"] > 0 and 0 < c["us_per_call_min"] <= c["us_per_call"]
        assert c["us_per_decision"] == pytest.approx(c["us_per_call"] / c["batch"])
        assert c["compile_s"] > 0
        assert c["peak_bytes"] > 0  # XLA's memory analysis of the compiled step
        assert c["kernels"]["fusions"] >= c["kernels"]["library_fusions"] >= 0
    ratios = {(r["name"], r["batch"]): r for r in result["ratios"]}
    assert set(ratios) == {("tmaze_step", 1), ("grid_world_step", 1)}
    by = {(c["impl"], c["name"]): c for c in result["cases"]}
    for (name, _), r in ratios.items():
        want = by[("pymdp", name)]["us_per_decision"] / by[("aifjax", name)]["us_per_decision"]
        assert r["speedup"] == pytest.approx(want)
        assert r["target"] == 1.0 and r["met"] == (r["speedup"] >= 1.0)


def test_compute_ratios__a_case_without_target_is_for_information():
    def case(impl, us):
        return {"impl": impl, "name": "tmaze_step", "batch": 64, "us_per_decision": us}

    (r,) = efe.compute_ratios([case("aifjax", 2.0), case("pymdp", 5.0)])
    assert r["speedup"] == pytest.approx(2.5) and r["target"] is None and r["met"] is None


def test_cpus__bad_spec_exits_and_keeps_the_affinity():
    started = os.sched_getaffinity(0)
    with pytest.raises(SystemExit, match="expected 'one', 'all'"):
        bench.main(["--quick", "--cpus", "first"])
    assert os.sched_getaffinity(0) == started
