"""The train_idqn entry point against real SUMO on cologne1 (episodes cut to a few decisions): a
2-episode training as a subprocess writes the checkpoint and the curve; a run stopped by SIGTERM
says so in one line and the same command resumes it; --ship copies the outputs."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import pytest

from benchmarks import train_idqn
from closedloop import training
from traffic_control import dqn, idqn

REPO = Path(__file__).resolve().parents[2]
TINY = """
[idqn]
channels = 4
hidden = [8]
buffer_capacity = 200
batch_size = 4
learning_starts = 4
target_sync = 5

[training]
checkpoint_every = 1
"""


@pytest.fixture
def tiny_config(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


def _command(out, config, *extra):
    return [sys.executable, "-m", "benchmarks.train_idqn", "--map", "cologne1", "--out", str(out),
            "--config", str(config), *extra]  # fmt: skip


def _rows(path):
    return list(csv.DictReader(path.read_text().splitlines()))


def test_subprocess__two_episodes_write_checkpoint_and_curve(resco_dir, tmp_path, tiny_config):
    out = tmp_path / "out"
    cmd = _command(out, tiny_config, "--episodes", "2", "--max-decisions", "8", "--no-progress")
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("cologne1: 2 episodes, 2 this session in ")
    rows = _rows(out / "curve.csv")
    assert [r["episode"] for r in rows] == ["0", "1"] and all(r["n_ticks"] == "8" for r in rows)
    cfg, _ = idqn.load_config(tiny_config)
    template = idqn.network_init(jax.random.key(0), cfg, idqn.Layout(1, 8, 4))
    _, meta = dqn.load_checkpoint(out / "policy.ckpt", cfg, template)
    assert meta["run"]["episodes"] == 2 and meta["run"]["max_decisions"] == 8
    assert (out / "curve.png").stat().st_size > 0


def test_subprocess__sigterm_then_resume(resco_dir, tmp_path, tiny_config):
    out = tmp_path / "out"
    cmd = _command(out, tiny_config, "--episodes", "12", "--workers", "1", "--max-decisions",
                   "4")  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    deadline = time.monotonic() + 90
    while not (out / "state.ckpt").exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert (out / "state.ckpt").exists(), "no checkpoint within 90 s"
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    lines = [ln for ln in err.splitlines() if ln.startswith("train_idqn: interrupted")]
    assert lines == [f"train_idqn: interrupted; {out / 'state.ckpt'} keeps the last checkpoint; "
                     "rerun the same command to resume"]  # fmt: skip
    saved = dqn.checkpoint_config((out / "state.ckpt").read_bytes())[1]["next_episode"]
    assert 1 <= saved < 12
    again = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=180)
    assert again.returncode == 0, again.stderr
    assert f"resuming idqn on cologne1 from {out / 'state.ckpt'} at episode {saved}" in again.stderr
    rows = _rows(out / "curve.csv")
    assert [int(r["episode"]) for r in rows] == list(range(12))


def test_main__ships_to_the_map_names(resco_dir, tmp_path, tiny_config, capsys, monkeypatch):
    out = tmp_path / "out"
    target = tmp_path / "checkpoints" / "cologne1.ckpt"
    monkeypatch.setattr(training, "shipped_network_policy", lambda name: target)
    argv = ["--map", "cologne1", "--episodes", "2", "--max-decisions", "4", "--out", str(out),
            "--config", str(tiny_config), "--no-progress", "--ship"]  # fmt: skip
    assert train_idqn.main(argv) == 0
    assert f"shipped {target} (+ cologne1_curve.csv, .png)" in capsys.readouterr().out
    assert target.read_bytes() == (out / "policy.ckpt").read_bytes()
    assert (target.parent / "cologne1_curve.png").is_file()


def test_main__ship_before_the_end_is_an_error(tmp_path, tiny_config, monkeypatch):
    monkeypatch.setattr(training, "train_network",
                        lambda *a, **kw: training.TrainResult(None, [], 0, 0, 0))  # fmt: skip
    argv = ["--map", "cologne1", "--out", str(tmp_path), "--config", str(tiny_config), "--ship"]
    with pytest.raises(SystemExit, match=r"--ship: .*not finished"):
        train_idqn.main(argv)
