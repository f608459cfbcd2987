"""The train_dqn entry point: arguments reach closedloop.training, what it prints, --ship.

One short real run (a tiny network, 2 episodes of 5 ticks); evaluation is faked here (the
trainer's tests run it against SUMO)."""

from __future__ import annotations

import json
import re

import pytest

from benchmarks import train_dqn
from closedloop import training
from traffic_control import dqn

TINY = """
[dqn]
hidden = [8, 8]
buffer_capacity = 100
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


def test_main__trains_prints_and_ships(tmp_path, tiny_config, capsys, monkeypatch):
    out = tmp_path / "out"
    shipped = tmp_path / "checkpoints" / "dqn_S3.ckpt"
    monkeypatch.setattr(training, "shipped_policy", lambda scenario: shipped)
    argv = ["--scenario", "3", "--episodes", "2", "--workers", "2", "--max-ticks", "5",
            "--out", str(out), "--config", str(tiny_config), "--no-progress", "--ship"]  # fmt: skip
    assert train_dqn.main(argv) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("S3: 2 episodes, 2 this session in ")
    assert f"outputs in {out}" in printed and f"shipped {shipped}" in printed
    cfg, _ = dqn.load_config(tiny_config)
    _, meta = dqn.load_policy_with_meta(shipped, cfg)
    assert meta["run"]["max_ticks"] == 5 and meta["run"]["episodes"] == 2
    assert shipped.with_suffix(".csv").read_bytes() == (out / "curve.csv").read_bytes()


def test_main__ship_before_the_end_is_an_error(tmp_path, tiny_config, monkeypatch):
    monkeypatch.setattr(training, "train", lambda *a, **kw: training.TrainResult(None, [], 0, 0, 0))
    argv = ["--scenario", "1", "--out", str(tmp_path), "--config", str(tiny_config), "--ship"]
    with pytest.raises(SystemExit, match=r"--ship: .*not finished"):
        train_dqn.main(argv)


def test_main__evaluate_prints_the_summary_as_json(tmp_path, tiny_config, capsys, monkeypatch):
    seen = {}

    def fake_evaluate(scenario, checkpoint, *, seeds, workers, cfg):
        seen.update(scenario=scenario, checkpoint=checkpoint, seeds=list(seeds), workers=workers,
                    cfg=cfg)  # fmt: skip
        return {"scenario": scenario, "dqn_cum_idle_mean": 1.5, "dqn": [{"seed": 1}],
                "rule_based": [{"seed": 1}]}  # fmt: skip

    monkeypatch.setattr(training, "evaluate", fake_evaluate)
    ckpt = tmp_path / "p.ckpt"
    argv = ["--scenario", "s4", "--evaluate", "--checkpoint", str(ckpt), "--eval-seeds", "3",
            "--workers", "1", "--config", str(tiny_config)]  # fmt: skip
    assert train_dqn.main(argv) == 0
    assert json.loads(capsys.readouterr().out) == {"scenario": "S4", "dqn_cum_idle_mean": 1.5}
    assert seen == dict(scenario="S4", checkpoint=ckpt, seeds=[1, 2, 3], workers=1,
                        cfg=dqn.load_config(tiny_config)[0])  # fmt: skip


def test_main__bad_config_names_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[dqn]\ngamma = 1.5\n")
    with pytest.raises(dqn.DQNConfigError, match=re.escape(str(bad)) + ".*gamma"):
        train_dqn.main(["--scenario", "1", "--config", str(bad)])
