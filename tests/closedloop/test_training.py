"""The trainer (closedloop.training) with the junction's DQN against real SUMO: short truncated
runs, outputs, exact resumption after an interruption, refusal of another run's checkpoint,
evaluation, shipping; the entry points' session (train_command). The network's IDQN through the
same loop is in test_net_training."""

from __future__ import annotations

import csv

import jax
import numpy as np
import pytest

from closedloop import training
from traffic_control import dqn

# Small network, real SUMO; episodes truncated to 15 decision ticks.
CFG = dqn.DQNConfig(hidden=(16, 16), buffer_capacity=500, batch_size=8, learning_starts=8,
                    target_sync=10)  # fmt: skip
PROTOCOL = dqn.TrainingProtocol(checkpoint_every=2)
TICKS = 15


def _train(out, **kw):
    args = dict(episodes=4, workers=2, out=out, cfg=CFG, protocol=PROTOCOL, max_ticks=TICKS,
                progress=False)  # fmt: skip
    args.update(kw)
    return training.train("S2", **args)


def _leaves_equal(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(np.array_equal(x, y) for x, y in zip(la, lb, strict=True))


def _no_wall(curve):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in curve]


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("dqn_full")
    return out, _train(out)


def test_scenario_name__numbers_and_names():
    assert training.scenario_name("s3") == training.scenario_name(3) == "S3"
    with pytest.raises(ValueError, match="scenario"):
        training.scenario_name("5")
    assert training.shipped_policy(2).name == "dqn_S2.ckpt"


def test_train__outputs_curve_and_policy(full_run):
    out, result = full_run
    assert {p.name for p in out.iterdir()} == {"state.ckpt", "policy.ckpt", "curve.csv",
                                               "curve.png"}  # fmt: skip
    with (out / "curve.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["episode"]) for r in rows] == [0, 1, 2, 3]
    assert [int(r["seed"]) for r in rows] == [42000, 42001, 42002, 42003]
    assert all(int(r["n_ticks"]) == TICKS for r in rows)
    # round(0.1 x 4) = 0 decay episodes: epsilon is eps_end throughout
    assert all(float(r["epsilon"]) == pytest.approx(0.05) for r in rows)
    assert all(float(r["cum_idle"]) >= 0 for r in rows)
    assert all(float(r["reward"]) < 0 for r in rows)
    # 2 sims x 15 ticks per chunk; 14 stored per sim; updates once 8 are stored, 2 per tick
    assert int(result.learner.buffer.size) == 4 * (TICKS - 1)
    assert int(rows[-1]["updates"]) == int(result.learner.train.updates) > 0
    params, meta = dqn.load_policy_with_meta(out / "policy.ckpt", CFG)
    assert _leaves_equal(params, result.learner.train.params)
    assert meta["run"]["scenario"] == "S2" and meta["run"]["max_ticks"] == TICKS
    assert meta["workers"] == 2 and meta["updates"] == int(result.learner.train.updates)
    assert (out / "curve.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "curve.csv").read_bytes().startswith(b"episode,seed,epsilon,reward,")


def test_train__resumes_exactly_after_an_interruption(tmp_path, full_run):
    _, uninterrupted = full_run
    first = _train(tmp_path, stop_after=2)
    assert first.episodes_run == 2 and len(first.curve) == 2
    assert not (tmp_path / "policy.ckpt").exists()  # not finished
    second = _train(tmp_path)
    assert second.episodes_run == 2
    assert _leaves_equal(second.learner.train, uninterrupted.learner.train)
    assert _leaves_equal(second.learner.buffer, uninterrupted.learner.buffer)
    assert _no_wall(second.curve) == _no_wall(uninterrupted.curve)
    # finished: running again does nothing more
    third = _train(tmp_path)
    assert third.episodes_run == 0 and len(third.curve) == 4


def test_train__refuses_a_checkpoint_of_another_run(full_run):
    out, _ = full_run
    with pytest.raises(ValueError, match="gamma"):
        _train(out, cfg=CFG.replace(gamma=0.5))
    with pytest.raises(ValueError, match="episodes"):
        _train(out, episodes=6)
    with pytest.raises(ValueError, match="learning_rate"):
        dqn.load_policy(out / "policy.ckpt", CFG.replace(learning_rate=0.1))


def test_ship__copies_policy_curve_and_figure(tmp_path, full_run, monkeypatch):
    out, _ = full_run
    target = tmp_path / "checkpoints" / "dqn_S2.ckpt"
    monkeypatch.setattr(training, "shipped_policy", lambda scenario: target)
    assert training.ship(out, "S2") == target
    for name, suffix in (("policy.ckpt", ".ckpt"), ("curve.csv", ".csv"), ("curve.png", ".png")):
        assert target.with_suffix(suffix).read_bytes() == (out / name).read_bytes()
    with pytest.raises(FileNotFoundError, match="not finished"):
        training.ship(tmp_path, "S2")


def test_train_command__prints_the_session_line_then_ships(tmp_path, capsys):
    result = training.TrainResult(None, [{}] * 3, 12.0, 6.0, 2)
    shipped = tmp_path / "p.ckpt"
    assert training.train_command("prog", "S1", tmp_path, lambda: result, lambda: shipped,
                                  ".csv, .png", workers=2) == 0  # fmt: skip
    assert capsys.readouterr().out.splitlines() == [
        f"S1: 3 episodes, 2 this session in 6.0 s (3.00 s/episode, W=2); total wall 12.0 s; "
        f"outputs in {tmp_path}",
        f"shipped {shipped} (+ .csv, .png)",
    ]


def test_train_command__ship_before_the_end_is_an_error(tmp_path):
    unfinished = training.TrainResult(None, [], 0, 0, 0)
    with pytest.raises(SystemExit, match=r"--ship: .*not finished"):
        training.train_command("prog", "S1", tmp_path, lambda: unfinished,
                               lambda: training.ship(tmp_path, "S1"))  # fmt: skip


def test_train_command__interrupted_says_what_a_rerun_resumes_from(tmp_path, capsys):
    def interrupted():
        raise KeyboardInterrupt

    assert training.train_command("prog", "S1", tmp_path, interrupted) == 130
    assert capsys.readouterr().err == (
        "\nprog: interrupted; no checkpoint yet (a rerun starts over); rerun the same command "
        "to resume\n"
    )
    (tmp_path / "state.ckpt").write_bytes(b"")
    assert training.train_command("prog", "S1", tmp_path, interrupted) == 130
    assert f"{tmp_path / 'state.ckpt'} keeps the last checkpoint" in capsys.readouterr().err


@pytest.mark.slow
def test_evaluate__greedy_dqn_and_rule_based_on_the_same_seeds(full_run):
    out, _ = full_run
    # the 4-episode policy is poor and may gridlock the junction: cap the runs at 1500 s
    report = training.evaluate("S2", out / "policy.ckpt", seeds=(1, 2), cfg=CFG, max_time=1500)
    assert report["seeds"] == [1, 2]
    assert report["rule_based_truncated"] == 2 and report["dqn_truncated"] == 2
    for name in ("dqn", "rule_based"):
        runs = report[name]
        assert [r["seed"] for r in runs] == [1, 2]
        assert all(r["n_ticks"] == 150 and r["cum_idle"] > 0 for r in runs)
        assert report[f"{name}_cum_idle_mean"] == pytest.approx(
            np.mean([r["cum_idle"] for r in runs])
        )
    # the rule-based controller switches at most every 2 and at least every 6 evaluations
    assert all(150 / 6 - 2 <= r["switches"] <= 150 / 2 + 1 for r in report["rule_based"])


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["S1", "S2", "S3"])
def test_shipped_checkpoint__beats_rule_based_idle_on_10_seeds(scenario):
    path = training.shipped_policy(scenario)
    assert path.is_file(), f"the shipped DQN checkpoint {path} is missing"
    report = training.evaluate(scenario, seeds=tuple(range(1, 11)))
    assert report["dqn_cum_idle_mean"] < report["rule_based_cum_idle_mean"], report
