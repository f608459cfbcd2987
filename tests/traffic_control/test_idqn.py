"""IDQN on networks (traffic_control.idqn): RESCO.md 8's state and reward against numpy, masked
actions, the masked Huber TD target against a brute force, the network's sizes, the config, and
the shipped checkpoints through the registry."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from traffic_control import dqn, idqn, registry
from traffic_control.network import LaneObs, PhasePlan, plan_arrays

SHIPPED_MAPS = ("cologne1", "cologne8", "ingolstadt7", "grid4x4")


def _plan(lanes: int = 4, actions: int = 3, real_lanes: int = 3, real_actions: int = 2):
    return PhasePlan(
        inbound=np.ones((actions, lanes)),
        outbound=np.zeros((actions, 1)),
        valid=np.arange(actions) < real_actions,
        choosable=np.arange(actions) < real_actions,
        lane_mask=np.arange(lanes) < real_lanes,
        out_mask=np.ones(1, bool),
        main=np.zeros(actions),
    )


def _obs(phase: int, lanes: int = 4, seed: int = 0) -> LaneObs:
    rng = np.random.default_rng(seed)
    queue = rng.integers(0, 9, lanes)
    approach = rng.integers(0, 9, lanes)
    return LaneObs(
        phase=np.int32(phase),
        count=queue + approach,
        queue=queue,
        approach=approach,
        wait=rng.uniform(0, 300, lanes),
        speed=rng.uniform(0, 60, lanes),
        bus=np.zeros(lanes, np.int32),
        out_queue=np.zeros(1, np.int32),
    )


def _drq_numpy(obs: LaneObs, real_lanes: int, lanes: int) -> np.ndarray:
    """RESCO.md 8 written out: one row per lane of the light, zero rows for padding."""
    out = np.zeros((lanes, 5))
    for n in range(real_lanes):
        out[n] = [
            1.0 if n == int(obs.phase) else 0.0,
            obs.approach[n] / 28,
            obs.wait[n] / 28,
            obs.queue[n] / 28,
            obs.speed[n] / 20 / 28,
        ]
    return out


@pytest.mark.parametrize("phase", [0, 1, 2, 3, -1])
def test_drq_norm__matches_resco_formula(phase):
    obs = _obs(phase, seed=phase + 5)
    got = np.asarray(idqn.drq_norm(obs, _plan().lane_mask))
    assert got.dtype == np.float32 and got.shape == (4, 5)
    # phase 3 sits on a padded lane row: no one-hot anywhere, as RESCO (the row does not exist)
    np.testing.assert_allclose(got, _drq_numpy(obs, 3, 4), rtol=1e-6)
    assert got[:, 0].sum() == (1.0 if 0 <= phase < 3 else 0.0)


def test_wait_norm__matches_resco_formula_and_clips():
    plan = _plan()
    obs = _obs(1)
    expected = np.clip(-obs.wait[:3].sum() / 224, -4, 4)
    got = idqn.wait_norm(obs, plan.lane_mask)
    assert got.dtype == jnp.float32
    np.testing.assert_allclose(float(got), expected, rtol=1e-6)
    heavy = obs._replace(wait=np.full(4, 1000.0))
    assert float(idqn.wait_norm(heavy, plan.lane_mask)) == -4.0
    assert float(idqn.wait_norm(obs._replace(wait=np.zeros(4)), plan.lane_mask)) == 0.0


def test_obs_vector__round_trips_through_split_vector():
    plan, obs = _plan(), _obs(1)
    layout = idqn.Layout(lights=2, lanes=4, actions=3)
    light = jnp.asarray([0.0, 1.0])
    vec = idqn.obs_vector(obs, plan, light)
    assert vec.shape == (layout.obs_dim,) == (5 * 4 + 3 + 2,)
    drq, valid, onehot = idqn.split_vector(vec, layout)
    np.testing.assert_allclose(drq, idqn.drq_norm(obs, plan.lane_mask))
    np.testing.assert_array_equal(valid, plan.valid)
    np.testing.assert_array_equal(onehot, light)


def test_network__resco_sizes():
    cfg = idqn.IDQNConfig()
    layout = idqn.Layout(lights=3, lanes=6, actions=4)
    params = idqn.network_init(jax.random.key(0), cfg, layout)["params"]
    shapes = sorted(tuple(x.shape) for x in jax.tree.leaves(params))
    # Conv2d(1 -> 64, 2x2); Linear((n_lanes - 1) 4 64 + L -> 64); Linear(64 -> 64); Linear(64 -> P)
    expected = sorted([(2, 2, 1, 64), (64,), ((6 - 1) * 4 * 64 + 3, 64), (64,), (64, 64), (64,),
                       (64, 4), (4,)])  # fmt: skip
    assert shapes == expected
    # PyTorch's default initialisation: |w| <= 1/sqrt(fan_in), biases included
    conv = params["Conv_0"]
    assert float(jnp.abs(conv["kernel"]).max()) <= 0.5 and float(jnp.abs(conv["bias"]).max()) <= 0.5


def test_act__never_picks_an_invalid_action():
    valid = jnp.asarray([True, False, True, False])
    q = jnp.asarray([0.0, 10.0, 1.0, 20.0])
    keys = jax.random.split(jax.random.key(1), 2000)
    explore = jax.vmap(idqn.act, in_axes=(0, None, None, None))(keys, q, valid, 1.0)
    assert set(np.unique(explore).tolist()) == {0, 2}
    greedy = jax.vmap(idqn.act, in_axes=(0, None, None, None))(keys[:10], q, valid, 0.0)
    assert set(np.unique(greedy).tolist()) == {2}


def test_q_values__invalid_actions_are_minus_infinity():
    cfg = idqn.IDQNConfig()
    plan = _plan()
    layout = idqn.Layout(lights=1, lanes=4, actions=3)
    params = idqn.network_init(jax.random.key(0), cfg, layout)
    vec = idqn.obs_vector(_obs(0), plan, jnp.ones(1))
    q = np.asarray(idqn.q_values(cfg, layout, params, vec))
    assert np.isfinite(q[:2]).all() and q[2] == -np.inf


def test_update__masked_huber_target_matches_brute_force():
    cfg = idqn.IDQNConfig()
    layout = idqn.Layout(lights=2, lanes=4, actions=3)
    state = idqn.train_init(jax.random.key(2), cfg, layout)
    state = state._replace(
        target_params=idqn.network_init(jax.random.key(3), cfg, layout)
    )  # a different target network, so online and target are told apart
    plan = _plan()
    light = jnp.asarray([1.0, 0.0])
    obs = jnp.stack([idqn.obs_vector(_obs(p, seed=p), plan, light) for p in range(3)])
    nxt = jnp.stack([idqn.obs_vector(_obs(p, seed=p + 7), plan, light) for p in range(3)])
    batch = dqn.Transition(obs=obs, action=jnp.asarray([0, 1, 1], jnp.int32),
                           reward=jnp.asarray([-1.0, -0.5, -3.0], jnp.float32), next_obs=nxt,
                           done=jnp.asarray([0.0, 1.0, 0.0], jnp.float32))  # fmt: skip

    def q_np(params, x):
        return np.asarray(idqn.q_values(cfg, layout, params, x), np.float64)

    q, q_next = q_np(state.params, obs), q_np(state.target_params, nxt)
    target = batch.reward + 0.99 * (1 - batch.done) * q_next[:, :2].max(axis=1)  # valid: 0, 1
    err = q[np.arange(3), batch.action] - target
    huber = np.where(np.abs(err) <= 1, 0.5 * err**2, np.abs(err) - 0.5).mean()
    _, metrics = idqn.update(cfg, layout, state, batch)
    np.testing.assert_allclose(float(metrics.loss), huber, rtol=1e-5)
    np.testing.assert_allclose(float(metrics.target_mean), target.mean(), rtol=1e-5)


def test_epsilon__linear_over_80_percent_of_agent_steps():
    cfg = idqn.IDQNConfig()
    eps = [float(idqn.epsilon(cfg, t, 100, 360)) for t in (0, 14_400, 28_800, 30_000)]
    np.testing.assert_allclose(eps, [1.0, 0.5, 0.0, 0.0], atol=1e-6)


def test_load_config__repo_toml_is_resco_and_unknown_fields_are_named(tmp_path):
    cfg, protocol = idqn.load_config()
    assert cfg == idqn.IDQNConfig()
    assert protocol.seed_base == 42000 and protocol.scenario == 0
    bad = tmp_path / "bad.toml"
    bad.write_text("[idqn]\ngama = 0.9\n")
    with pytest.raises(idqn.IDQNConfigError, match=r"gama"):
        idqn.load_config(bad)
    bad.write_text("[idqn]\ngamma = 1.5\n")
    with pytest.raises(idqn.IDQNConfigError, match=r"idqn\.gamma"):
        idqn.load_config(bad)


def _map_plans(name):
    from closedloop.training import map_scenario
    from sumo_bridge import signal_plans

    return plan_arrays(signal_plans(map_scenario(name, 0)))


@pytest.mark.parametrize("name", SHIPPED_MAPS)
def test_shipped_checkpoint__loads_through_the_registry_and_decides(resco_dir, name):
    plans = _map_plans(name)
    path = registry.network_checkpoint_path("idqn", name)
    controller, params = registry.make("idqn", plans=plans, checkpoint=path)
    lights = plans.valid.shape[0]
    assert controller.name == "idqn" and controller.detection_m == 200.0
    assert params.light.shape == (lights, lights)
    lanes = plans.lane_mask.shape[1]
    rng = np.random.default_rng(0)
    obs = LaneObs(
        phase=np.zeros(lights, np.int32),
        count=rng.integers(0, 5, (lights, lanes)),
        queue=rng.integers(0, 5, (lights, lanes)),
        approach=rng.integers(0, 5, (lights, lanes)),
        wait=rng.uniform(0, 100, (lights, lanes)),
        speed=rng.uniform(0, 30, (lights, lanes)),
        bus=np.zeros((lights, lanes), np.int32),
        out_queue=np.zeros((lights, plans.out_mask.shape[1]), np.int32),
    )
    state = jax.vmap(controller.init)(params)
    keys = jax.random.split(jax.random.key(0), lights)
    _, action, trace = jax.jit(jax.vmap(controller.step))(keys, params, state, obs)
    action = np.asarray(action)
    assert action.shape == (lights,)
    assert plans.valid[np.arange(lights), action].all()
    assert np.isneginf(np.asarray(trace.q)[~plans.valid]).all()


def test_checkpoint__differing_config_is_refused_naming_the_field(resco_dir, tmp_path):
    plans = _map_plans("cologne1")
    layout = idqn.Layout.of(plans)
    cfg = idqn.IDQNConfig()
    net = idqn.network_init(jax.random.key(0), cfg, layout)
    path = tmp_path / "p.ckpt"
    other = cfg.replace(gamma=0.9)
    path.write_bytes(dqn.checkpoint_to_bytes(other, net, {"layout": idqn.layout_meta(layout)}))
    with pytest.raises(ValueError, match=r"gamma \(checkpoint 0\.9, current 0\.99\)"):
        idqn.idqn_params(plans, path, cfg)
    path.write_bytes(dqn.checkpoint_to_bytes(cfg, net, {"layout": idqn.layout_meta(layout)}))
    params = idqn.idqn_params(plans, path, cfg)
    np.testing.assert_array_equal(params.net["params"]["Conv_0"]["kernel"][0],
                                  net["params"]["Conv_0"]["kernel"])  # fmt: skip
    with pytest.raises(ValueError, match=r"trained for a map of layout"):
        idqn.idqn_params(_map_plans("cologne8"), path, cfg)


def test_dqn_config_to_dict__unchanged_for_the_paper_dqn():
    cfg, _ = dqn.load_config()
    stored, _ = dqn.checkpoint_config(registry.checkpoint_path("dqn", 1).read_bytes())
    assert dqn.config_to_dict(cfg) == stored
    assert isinstance(dqn.config_to_dict(cfg)["hidden"], list)
