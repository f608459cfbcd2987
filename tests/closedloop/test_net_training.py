"""IDQN training on a network (closedloop.training.train_network) against real SUMO on cologne1:
outputs, terminal transitions, an interrupted training resumed to the same weights, run
identity."""

from __future__ import annotations

import csv

import jax
import numpy as np
import pytest

from closedloop import training
from traffic_control import dqn, idqn

TINY = idqn.IDQNConfig(channels=4, hidden=(8,), buffer_capacity=200, batch_size=4,
                       learning_starts=4, target_sync=5)  # fmt: skip
PROTOCOL = idqn.TrainingProtocol(checkpoint_every=1, workers=2)
DECISIONS = 6  # observations per episode: 5 actions


def _train(out, **kw):
    args = dict(episodes=4, out=out, cfg=TINY, protocol=PROTOCOL, max_decisions=DECISIONS,
                progress=False)  # fmt: skip
    return training.train_network("cologne1", **{**args, **kw})


@pytest.fixture(scope="module")
def full(resco_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    return out, _train(out)


def test_train__writes_policy_curve_and_terminal_transitions(full):
    out, result = full
    assert {p.name for p in out.iterdir()} >= {"state.ckpt", "policy.ckpt", "curve.csv",
                                                "curve.png"}  # fmt: skip
    rows = list(csv.DictReader((out / "curve.csv").read_text().splitlines()))
    assert [int(r["episode"]) for r in rows] == [0, 1, 2, 3]
    assert [int(r["seed"]) for r in rows] == [42000, 42001, 42002, 42003]
    assert all(int(r["n_ticks"]) == DECISIONS for r in rows)
    # epsilon: 1 -> 0 over round(0.8 x 4) = 3 episodes of 5 agent steps
    np.testing.assert_allclose([float(r["epsilon"]) for r in rows], [1, 2 / 3, 1 / 3, 0], atol=1e-5)
    assert all(float(r["delay_mean"]) > 0 for r in rows)
    buf = result.learner.buffer
    # 4 episodes x 5 transitions of the one light, the last of each terminal
    assert int(buf.size) == 20 and float(buf.data.done[:20].sum()) == 4.0
    # one update per simulation and stored tick once 4 transitions are stored: ticks 3-6 of the
    # first chunk, 2-6 of the second (none at an episode's first observation)
    assert int(result.learner.train.updates) == 2 * 4 + 2 * 5
    _, meta = dqn.load_checkpoint(out / "policy.ckpt", TINY,
                                       idqn.network_init(jax.random.key(0), TINY,
                                                         idqn.Layout(1, 8, 4)))  # fmt: skip
    assert meta["layout"] == {"lights": 1, "lanes": 8, "actions": 4}
    assert meta["run"]["max_decisions"] == DECISIONS and meta["run"]["episodes"] == 4


def test_train__interrupted_then_resumed_equals_uninterrupted(full, tmp_path, capsys):
    _, uninterrupted = full
    first = _train(tmp_path, stop_after=2)
    assert first.episodes_run == 2 and not (tmp_path / "policy.ckpt").exists()
    resumed = _train(tmp_path, progress=True)
    assert "resuming idqn on cologne1" in capsys.readouterr().err
    assert resumed.episodes_run == 2 and len(resumed.curve) == 4
    a, b = resumed.learner.train.params, uninterrupted.learner.train.params
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_train__state_of_another_run_is_refused(full, tmp_path):
    out, _ = full
    (tmp_path / "state.ckpt").write_bytes((out / "state.ckpt").read_bytes())
    with pytest.raises(ValueError, match=r"another training run: episodes \(checkpoint 4, now 6\)"):
        _train(tmp_path, episodes=6)
    with pytest.raises(ValueError, match=r"differing fields: gamma"):
        _train(tmp_path, cfg=TINY.replace(gamma=0.5))


def test_ship__copies_policy_and_curve(full, tmp_path, monkeypatch):
    out, _ = full
    target = tmp_path / "idqn" / "cologne1.ckpt"
    monkeypatch.setattr(training, "shipped_network_policy", lambda name: target)
    assert training.ship_network(out, "cologne1") == target
    assert target.read_bytes() == (out / "policy.ckpt").read_bytes()
    assert (tmp_path / "idqn" / "cologne1_curve.csv").read_bytes() == (
        out / "curve.csv"
    ).read_bytes()
    with pytest.raises(FileNotFoundError, match="not finished"):
        training.ship_network(tmp_path, "cologne1")


def test_map_scenario__unknown_map_names_the_known():
    with pytest.raises(ValueError, match=r"unknown map 'nowhere'; known maps: .*cologne1"):
        training.map_scenario("nowhere", 0)
