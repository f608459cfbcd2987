"""`python -m benchmarks.compare_sweeps`: equal outputs pass, a changed metric or action fails."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[2]


def _sweep_dir(path, idle=100.0, action=0, trace=1.0):
    path.mkdir()
    runs = pd.DataFrame(
        {
            "scenario": [1, 1],
            "controller": ["aif", "aif"],
            "seed": [1, 2],
            "cum_idle": [idle, 5.0],
            "config_hash": ["x", "y"],
        }
    )
    ticks = pd.DataFrame(
        {
            "scenario": 1,
            "controller": "aif",
            "seed": np.repeat([1, 2], 3),
            "tick": np.tile([1, 2, 3], 2),
            "action": [action, 1, 0, 1, 1, 0],
            "trace_G_0": [trace, 2.0, 3.0, 4.0, 5.0, 6.0],
        }
    )
    runs.to_parquet(path / "runs.parquet")
    ticks.to_parquet(path / "ticks.parquet")
    return path


def _compare(a, b):
    cmd = [sys.executable, "-m", "benchmarks.compare_sweeps", str(a), str(b)]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)


def test_compare_sweeps__equal_outputs_are_identical_up_to_trace_rounding(tmp_path):
    a = _sweep_dir(tmp_path / "a")
    b = _sweep_dir(tmp_path / "b", trace=1.0 + 1e-15)
    got = _compare(a, b)
    assert got.returncode == 0, got.stdout
    assert got.stdout.splitlines()[-1] == "identical: yes"


def test_compare_sweeps__a_changed_metric_or_action_is_reported(tmp_path):
    a = _sweep_dir(tmp_path / "a")
    got = _compare(a, _sweep_dir(tmp_path / "b", idle=101.0))
    assert got.returncode == 1
    assert "runs.parquet cum_idle: 1 rows differ" in got.stdout
    got = _compare(a, _sweep_dir(tmp_path / "c", action=1))
    assert got.returncode == 1
    assert "actions identical on every tick: no" in got.stdout
