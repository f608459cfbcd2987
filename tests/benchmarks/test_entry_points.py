"""Every entry point under benchmarks/ starts as a user starts it, as a subprocess: `--help`
exits 0 with its usage. What each one computes is tested in its own file (several of them as
subprocesses too, the interrupt signals included)."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
ENTRY_POINTS = sorted(p.stem for p in (REPO / "benchmarks").glob("*.py") if p.stem != "__init__")


def test_entry_points__each_answers_help_as_a_subprocess():
    assert len(ENTRY_POINTS) >= 10
    started = {  # all at once: each spends its time importing
        name: subprocess.Popen(
            [sys.executable, "-m", f"benchmarks.{name}", "--help"],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for name in ENTRY_POINTS
    }
    failed = {}
    for name, proc in started.items():
        out, err = proc.communicate(timeout=300)
        if proc.returncode != 0 or "usage:" not in out:
            failed[name] = (proc.returncode, err[-2000:])
    assert failed == {}
