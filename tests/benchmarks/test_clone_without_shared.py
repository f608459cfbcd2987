"""A user's checkout has no `../shared`: RESCO's maps come from the installed sumo-rl, RESCO's
signal table and the configs from the package data. The sweep command runs a RESCO map there."""

import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd

REPO = Path(__file__).resolve().parents[2]


def _copy_checkout(target: Path) -> Path:
    """The repository's files as a clone has them (tracked and untracked-not-ignored), in a
    folder with no `shared` beside it."""
    listed = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"], cwd=REPO, check=True,
        capture_output=True, text=True,
    ).stdout.split()  # fmt: skip
    for name in listed:
        src = REPO / name
        if src.is_file():
            (target / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, target / name)
    return target


def test_sweep__a_resco_map_runs_in_a_checkout_without_shared(tmp_path):
    clone = _copy_checkout(tmp_path / "clone")
    assert not (clone.parent / "shared").exists()
    where = subprocess.run(
        [sys.executable, "-c", "import traffic_control; print(traffic_control.__file__)"],
        cwd=clone, check=True, capture_output=True, text=True,
    ).stdout.strip()  # fmt: skip
    assert Path(where).is_relative_to(clone)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "benchmarks.sweep", "--config", "resco", "--maps", "cologne1",
           "--controllers", "max_pressure", "--seeds", "1", "--out", str(out),
           "--no-timing"]  # fmt: skip
    proc = subprocess.run(cmd, cwd=clone, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    runs = pd.read_parquet(out / "runs.parquet")
    assert runs[["map", "controller", "seed", "status"]].values.tolist() == [
        ["cologne1", "max_pressure", 1, "ok"]
    ]
    assert runs["delay_mean"].iloc[0] > 0
    assert (out / "report.md").is_file()
    assert (clone / ".cache").is_dir()  # caches go under the current folder, not the package
