"""The train_ippo entry point against real SUMO through vector_env on cologne1 (episodes cut to a
few decisions, a tiny network whose PPO updates every 8 steps): a 4-episode training as a
subprocess writes the checkpoint and the curve, and a training of 2 episodes extended to 4 from
its state.ckpt ends with the same curve and the same networks."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np

from closedloop import ippo_training
from traffic_control import dqn, ippo
from traffic_control.idqn import Layout

REPO = Path(__file__).resolve().parents[2]
TINY = """
[ippo]
channels = 4
hidden = [8]
update_interval = 8
minibatch_size = 4
epochs = 2

[training]
checkpoint_every = 2
workers = 2
"""


def _rows(path):
    return list(csv.DictReader(path.read_text().splitlines()))


def test_subprocess_trains_and_a_resumed_run_ends_the_same(tmp_path):
    config = tmp_path / "tiny.toml"
    config.write_text(TINY)
    full = tmp_path / "full"
    cmd = [sys.executable, "-m", "benchmarks.train_ippo", "--map", "cologne1", "--out", str(full),
           "--config", str(config), "--episodes", "4", "--max-decisions", "6",
           "--no-progress"]  # fmt: skip
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("cologne1: 4 episodes, 4 this session in ")
    rows = _rows(full / "curve.csv")
    assert [r["episode"] for r in rows] == ["0", "1", "2", "3"]
    assert [r["seed"] for r in rows] == ["42000", "42001", "42002", "42003"]
    assert all(r["n_ticks"] == "6" for r in rows) and rows[-1]["updates"] == "3"  # 12 ticks / T = 4
    cfg, protocol = ippo.load_config(config)
    template = ippo.network_init(jax.random.key(0), cfg, Layout(1, 8, 4))
    params, meta = dqn.load_checkpoint(full / "policy.ckpt", cfg, template)
    assert meta["episodes"] == 4 and meta["layout"] == {"lights": 1, "lanes": 8,
                                                               "actions": 4}  # fmt: skip
    assert (full / "curve.png").stat().st_size > 0

    part = tmp_path / "part"
    kw = dict(out=part, cfg=cfg, protocol=protocol, max_decisions=6, progress=False)
    first = ippo_training.train_ippo("cologne1", episodes=2, **kw)  # finished at 2 ...
    assert first.episodes_run == 2 and (part / "policy.ckpt").exists()
    second = ippo_training.train_ippo("cologne1", episodes=4, **kw)  # ... then extended to 4
    assert second.episodes_run == 2
    got = _rows(part / "curve.csv")
    assert [(r["reward"], r["updates"]) for r in got] == [(r["reward"], r["updates"]) for r in rows]
    resumed, _ = dqn.load_checkpoint(part / "policy.ckpt", cfg, template)
    for a, b in zip(jax.tree.leaves(resumed), jax.tree.leaves(params), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
