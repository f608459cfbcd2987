"""`python -m benchmarks.heavy_profile`: the committed profiles are the fit it prints and writes."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

from sumo_bridge.scenario import SCENARIO_DIR

REPO = Path(__file__).resolve().parents[2]


def _run(*args):
    cmd = [sys.executable, "-m", "benchmarks.heavy_profile", *args]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)


def test_main__write_reproduces_committed_scenario(tmp_path, reference_dir):
    path = tmp_path / "paper.toml"
    shutil.copy(SCENARIO_DIR / "paper.toml", path)
    text = path.read_text()
    # a damaged block: the fit must not depend on what the file held
    start = text.index("[demand.profiles.bus_e_to_w]")
    path.write_text(text[:start] + text[text.index("[demand.profiles.bus_w_to_e]") :])
    proc = _run("--scenario", str(path), "--write")
    assert proc.returncode == 0, proc.stderr
    assert "unknown profile 'bus_e_to_w'" in proc.stderr  # the damaged file, noted
    assert path.read_text() == text  # the committed values are the default fit
    rows = re.findall(r"^(bus|truck)_(\w+)\s+(\d+)\s+(\S+)\s+(\S+)\s+(\S+)$", proc.stdout, re.M)
    assert len(rows) == 8
    assert all(float(r[4]) > 0.05 for r in rows)
    assert min(float(r[3]) for r in rows) < 0.05  # m(t)-proportional bus e_to_w is rejected
    assert "gap shape k-hat per route: e_to_w " in proc.stdout  # the default: a shape per route


def test_main__mismatched_counts_exit_2(tmp_path, reference_dir):
    path = tmp_path / "paper.toml"
    text = (SCENARIO_DIR / "paper.toml").read_text()
    path.write_text(text.replace('vtype = "bus", count = 72', 'vtype = "bus", count = 70', 1))
    proc = _run("--scenario", str(path), "--replicates", "2")
    assert proc.returncode == 2
    assert "72 vehicles of route 'e_to_w' and type 'bus'" in proc.stderr
