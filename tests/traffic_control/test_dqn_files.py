"""DQN configs/models/dqn.toml (msgspec validation naming file and field), checkpoints (round
trip, config mismatch), the shipped checkpoints, and the greedy controller (key-first step)."""

from __future__ import annotations

from pathlib import Path

import flax.serialization
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from traffic_control import dqn, registry
from traffic_control.types import Observation

REPO = Path(__file__).resolve().parents[2] / "traffic_control"
SMALL = dqn.DQNConfig(hidden=(32, 32), buffer_capacity=2000, batch_size=32, learning_starts=32,
                      learning_rate=3e-3, gamma=0.5, target_sync=50)  # fmt: skip
SHIPPED = sorted((REPO / "checkpoints" / "dqn").glob("dqn_S*.ckpt"))


def _leaves_equal(a, b) -> bool:
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(
        x.dtype == y.dtype and np.array_equal(x, y) for x, y in zip(la, lb, strict=True)
    )


def _np_q(params, x):
    """Brute-force MLP forward pass in numpy (the oracle for the controller)."""
    layers = params["params"]
    h = np.asarray(x, np.float64)
    for i in range(len(layers)):
        dense = layers[f"Dense_{i}"]
        h = h @ np.asarray(dense["kernel"]) + np.asarray(dense["bias"])
        if i < len(layers) - 1:
            h = np.maximum(h, 0.0)
    return h


# ---------------------------------------------------------------------------------------------
# Config


def test_config__defaults_are_spec7():
    cfg = dqn.DQNConfig()
    assert cfg.hidden == (128, 128)
    assert (cfg.buffer_capacity, cfg.batch_size, cfg.learning_starts) == (50_000, 64, 64)
    assert (cfg.learning_rate, cfg.gamma, cfg.target_sync) == (1e-3, 0.99, 360)
    assert (cfg.eps_start, cfg.eps_end, cfg.eps_decay_fraction) == (1.0, 0.05, 0.1)
    assert (cfg.reward_idle, cfg.reward_co2, cfg.reward_bus) == (1.0, 1e-4, 0.5)
    assert cfg.max_time == 4000.0
    assert hash(cfg) == hash(dqn.DQNConfig()) and cfg == dqn.DQNConfig()  # a static jit argument


def test_load_config__the_shipped_file_is_spec7_and_the_paper_protocol():
    cfg, protocol = dqn.load_config()
    assert cfg == dqn.DQNConfig()
    assert [protocol.episodes_for(s) for s in dqn.SCENARIOS] == [1000, 500, 1000, 500]
    assert (protocol.network, protocol.seed_base, protocol.init_seed) == ("paper", 42000, 0)
    assert protocol.checkpoint_every == 10
    assert dqn.load_config(REPO / "configs" / "models" / "dqn.toml") == (cfg, protocol)
    with pytest.raises(ValueError, match="S5"):
        protocol.episodes_for("S5")


def test_config__dict_round_trip_and_replace():
    cfg = SMALL.replace(hidden=(16, 8, 4))
    table = dqn.config_to_dict(cfg)
    assert table["hidden"] == [16, 8, 4]  # plain lists, as a checkpoint's JSON records them
    assert dqn.config_from_dict(table) == cfg
    assert dqn.config_from_dict({}) == dqn.DQNConfig()


@pytest.mark.parametrize(
    ("table", "field"),
    [
        ({"hiden": [128]}, "hiden"),
        ({"hidden": []}, "hidden"),
        ({"hidden": "128"}, "hidden"),
        ({"hidden": [128, 0]}, "hidden"),
        ({"batch_size": 0}, "batch_size"),
        ({"batch_size": 64.0}, "batch_size"),
        ({"batch_size": True}, "batch_size"),
        ({"gamma": 1.0}, "gamma"),
        ({"learning_rate": -1.0}, "learning_rate"),
        ({"eps_end": 1.5}, "eps_end"),
        ({"learning_starts": 10, "buffer_capacity": 5}, "learning_starts"),
        ({"max_time": float("nan")}, "max_time"),
        ({"reward_co2": float("inf")}, "reward_co2"),
    ],
)
def test_config__bad_field_names_the_field(table, field):
    with pytest.raises(dqn.DQNConfigError, match=field):
        dqn.config_from_dict(table)
    with pytest.raises((ValueError, TypeError), match=field):  # built in Python: same checks
        dqn.DQNConfig(**table)


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("[dqn]\ngamma = 2.0\n", r"dqn\.gamma"),
        ("[dqn]\nhidden = [128, 128]\nbatchsize = 64\n", "batchsize"),
        ("[training]\nepisodes = {S1 = 10}\n", r"training\.episodes: .*S2"),
        ("[training]\nepisodes = {S1 = 1, S2 = 1, S3 = 1, S4 = 0}\n", r"episodes\.S4"),
        ("[training]\ncheckpoint_every = 0\n", "checkpoint_every"),
        ("[training]\nseed_base = '42000'\n", "seed_base"),
        ("[dqn]\n[training]\n[extra]\n", "extra"),
        ("[dqn\n", "not valid TOML"),
    ],
)
def test_load_config__errors_name_the_file_and_the_field(tmp_path, text, where):
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(dqn.DQNConfigError, match=where) as err:
        dqn.load_config(bad)
    assert str(err.value).startswith(str(bad))


# ---------------------------------------------------------------------------------------------
# Checkpoints


def _learner(cfg, ticks=3, n_sims=2):
    learner = dqn.learner_init(jax.random.key(3), cfg, n_sims)
    obs = jnp.arange(n_sims * dqn.OBS_DIM, dtype=jnp.float32).reshape(n_sims, dqn.OBS_DIM)
    for t in range(ticks):
        learner, _, _ = dqn.train_tick(cfg, jax.random.key(t), learner, obs + t,
                                       -jnp.ones(n_sims), jnp.ones(n_sims, bool), 0.5)  # fmt: skip
    return learner


def test_checkpoint__round_trips_the_learner_and_meta():
    cfg = SMALL.replace(learning_starts=2, batch_size=2)
    learner = _learner(cfg)
    assert int(learner.train.updates) > 0
    meta = {"episode": 12, "curve": [[0, 1.0, -3.5]]}
    data = dqn.checkpoint_to_bytes(cfg, learner, meta)
    template = dqn.learner_init(jax.random.key(99), cfg, 2)
    restored, restored_meta = dqn.checkpoint_from_bytes(cfg, template, data)
    assert restored_meta == meta
    assert jax.tree.structure(restored) == jax.tree.structure(learner)
    assert _leaves_equal(restored, learner)
    config, stored_meta = dqn.checkpoint_config(data)
    assert config == dqn.config_to_dict(cfg) and stored_meta == meta
    # training continues from the restored state exactly as from the original
    args = (jnp.ones((2, 6)), jnp.zeros(2), jnp.ones(2, bool), 0.1)
    a = dqn.train_tick(cfg, jax.random.key(5), learner, *args)[0]
    b = dqn.train_tick(cfg, jax.random.key(5), restored, *args)[0]
    assert _leaves_equal(a.train, b.train)


def test_checkpoint__config_mismatch_names_the_fields(tmp_path):
    params = dqn.network_init(jax.random.key(0), SMALL)
    data = dqn.checkpoint_to_bytes(SMALL, params)
    other = SMALL.replace(gamma=0.9, target_sync=7)
    with pytest.raises(ValueError, match="gamma") as err:
        dqn.checkpoint_from_bytes(other, params, data)
    assert "target_sync" in str(err.value) and "hidden" not in str(err.value)
    with pytest.raises(ValueError, match="not a DQN checkpoint"):
        dqn.checkpoint_from_bytes(SMALL, params, b"garbage")
    wrong_shape = dqn.network_init(jax.random.key(0), SMALL.replace(hidden=(8, 8)))
    with pytest.raises(ValueError, match="shape"):
        dqn.checkpoint_from_bytes(SMALL, wrong_shape, data)
    path = tmp_path / "policy.ckpt"
    path.write_bytes(data)
    assert _leaves_equal(dqn.load_policy(path, SMALL), params)
    with pytest.raises(ValueError, match=f"{path}.*learning_rate"):
        dqn.load_policy(path, SMALL.replace(learning_rate=0.1))
    with pytest.raises(ValueError, match="hidden"):  # default: configs/models/dqn.toml
        dqn.load_policy(path)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_checkpoint__loads_unchanged_under_the_toml_config(path):
    params, meta = dqn.load_policy_with_meta(path)
    # the arrays are the stored ones, bit for bit (msgpack decoded directly as the oracle)
    stored = flax.serialization.msgpack_restore(path.read_bytes())["state"]
    assert _leaves_equal(params, jax.tree.map(np.asarray, stored))
    shapes = [np.shape(x) for x in jax.tree.leaves(params)]  # (bias, kernel) per layer
    assert shapes == [(128,), (6, 128), (128,), (128, 128), (2,), (128, 2)]
    assert meta["workers"] == 2 and meta["run"]["scenario"] == path.stem.removeprefix("dqn_")
    assert dqn.checkpoint_config(path.read_bytes())[0] == dqn.config_to_dict(dqn.DQNConfig())


def test_shipped_checkpoints__all_four_present():
    assert [p.name for p in SHIPPED] == [f"dqn_S{n}.ckpt" for n in range(1, 5)]


# ---------------------------------------------------------------------------------------------
# Controller


def test_controller__greedy_key_first_and_vmapped():
    ctrl = dqn.make_dqn()
    assert ctrl.name == "dqn" and ctrl.light_policy == "every_tick"
    params = dqn.network_init(jax.random.key(4), SMALL)
    state = ctrl.init(params)
    rng = np.random.default_rng(0)
    obs = Observation(
        count=jnp.asarray(rng.integers(0, 30, (8, 2))),
        co2=jnp.asarray(rng.uniform(0, 8e4, (8, 2))),
        bus=jnp.asarray(rng.integers(0, 3, (8, 2))),
    )
    states = jax.tree.map(lambda x: jnp.broadcast_to(x, (8, *x.shape)), state)
    keys = jax.random.split(jax.random.key(0), 8)
    new, actions, trace = jax.jit(jax.vmap(ctrl.step, in_axes=(0, None, 0, 0)))(
        keys, params, states, obs
    )
    x = np.concatenate([obs.count, obs.co2, obs.bus], axis=1)
    np.testing.assert_array_equal(actions, np.argmax(_np_q(params, x), axis=1))
    np.testing.assert_array_equal(new.last_action, actions)
    assert trace.q.shape == (8, 2) and actions.dtype == jnp.int32
    one = ctrl.step(keys[0], params, state, jax.tree.map(lambda v: v[0], obs))
    assert int(one[1]) == int(actions[0])
    with pytest.raises(ValueError, match="one simulation"):
        ctrl.step(keys[0], params, state, obs)


def test_controller__the_registry_builds_it_with_a_shipped_policy():
    ctrl, params = registry.make("dqn", scenario=2)
    assert ctrl.name == "dqn" and ctrl.light_policy == "every_tick"
    assert _leaves_equal(params, dqn.load_policy(REPO / "checkpoints" / "dqn" / "dqn_S2.ckpt"))
    obs = Observation(count=jnp.asarray([10, 0]), co2=jnp.zeros(2), bus=jnp.zeros(2, jnp.int32))
    _, action, _ = ctrl.step(jax.random.key(0), params, ctrl.init(params), obs)
    assert int(action) == int(np.argmax(_np_q(params, np.array([10, 0, 0, 0, 0, 0]))))
