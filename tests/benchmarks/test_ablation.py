"""`python -m benchmarks.ablation` as a user runs it: a subprocess on real SUMO, on one seed,
writing ablation.csv with its columns and ablation.md; rerunning the command resumes."""

import os
import subprocess
import sys
from pathlib import Path

import pandas as pd

from closedloop import ablation

REPO = Path(__file__).resolve().parents[2]
COLUMNS = ["difference", "direction", "scenario", "metric", "mean_diff", "ci_low", "ci_high",
           "p_value"]  # fmt: skip


def _run(args, tmp_path, timeout=900):
    env = dict(os.environ, TMPDIR=str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir(exist_ok=True)
    cmd = [sys.executable, "-m", "benchmarks.ablation", *args]
    proc = subprocess.run(
        cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )
    return proc.returncode, proc.stdout, proc.stderr


def test_ablation__writes_the_table_and_resumes(tmp_path):
    out = tmp_path / "abl"
    only = ["aif_reference -> paper: crossed", "aif_reference -> paper: noise"]
    args = [
        "--seeds",
        "1-2",
        "--scenarios",
        "1",
        "--workers",
        "2",
        "--out",
        str(out),
        "--only",
        *only,
    ]
    code, _, stderr = _run(args, tmp_path)
    assert code == 0, stderr[-3000:]
    table = pd.read_csv(out / "ablation.csv")
    assert list(table.columns[: len(COLUMNS)]) == COLUMNS
    assert set(table.difference) == {"crossed weights", "noise on in S1"}
    assert set(table.metric) == set(ablation.METRICS)
    assert (table.n == 2).all() and (table.scenario == 1).all()
    assert (table.ci_low <= table.mean_diff + 1e-9).all()
    assert (table.mean_diff <= table.ci_high + 1e-9).all()
    md = (out / "ablation.md").read_text()
    assert "## aif_reference -> paper" in md and "| crossed weights | 1 | 2 |" in md
    # rerunning the same command runs nothing and writes the same table
    code, _, stderr = _run(args, tmp_path)
    assert code == 0, stderr[-3000:]
    assert "6 runs (6 already done)" in stderr
    pd.testing.assert_frame_equal(pd.read_csv(out / "ablation.csv"), table)


def test_ablation__unknown_difference_is_a_clear_error(tmp_path):
    code, _, stderr = _run(["--only", "no such thing", "--out", str(tmp_path / "x")], tmp_path)
    assert code == 2 and "no difference matches" in stderr


def test_variants__names_spell_their_options_and_are_distinct():
    for study in (ablation.differences_study(), ablation.gridlock_study()):
        keys = [(v.name, v.scenario_key) for v in study]
        assert len(set(keys)) == len(keys)
        named = {v.name for v in study}
        assert all(v.reference in named | {"aif_reference"} for v in study if v.against)
    assert ablation._v("x", "d", "aif", weights="crossed").name == "aif[weights=crossed]"
