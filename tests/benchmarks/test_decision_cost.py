"""`python -m benchmarks.decision_cost` as a user runs it (tiny sizes)."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_decision_cost__prints_per_light_costs_and_the_ratio(tmp_path):
    cmd = [sys.executable, "-m", "benchmarks.decision_cost", "--map", "cologne3", "--rows", "2",
           "--repeats", "2", "--controllers", "max_pressure", "random",
           "--json", str(tmp_path / "d.json")]  # fmt: skip
    got = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert got.returncode == 0, got.stderr
    lines = got.stdout.splitlines()
    assert lines[-1].startswith("ratio cologne3/cologne1: ")
    assert any("3 lights x 2 rows" in line and "per light-decision" in line for line in lines)
    assert (tmp_path / "d.json").stat().st_size > 100
