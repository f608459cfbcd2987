"""IPPO on networks (traffic_control.ippo): GAE against a loop written out, the PPO update moving
each light's own policy toward its advantaged green (and no other light's), masked actions, the
network's sizes and init, the config's errors, and checkpoints through the controller."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sumo_bridge.config import ConfigError
from traffic_control import dqn, ippo
from traffic_control.idqn import Layout, drq_norm, layout_meta
from traffic_control.network import LaneObs, PhasePlan

SMALL = ippo.IPPOConfig(channels=4, hidden=(16,), update_interval=64, minibatch_size=32,
                        learning_rate=3e-3)  # fmt: skip
LAYOUT = Layout(lights=2, lanes=3, actions=3)


def _plans(valid=((1, 1, 0), (1, 1, 1))) -> PhasePlan:
    valid = np.asarray(valid, bool)
    lights, actions = valid.shape
    return PhasePlan(
        inbound=np.ones((lights, actions, 3)), outbound=np.zeros((lights, actions, 1)),
        valid=valid, choosable=valid, lane_mask=np.array([[1, 1, 0], [1, 1, 1]], bool),
        out_mask=np.ones((lights, 1), bool), main=np.zeros((lights, actions)),
    )  # fmt: skip


def _gae_loop(r, v, nv, term, gamma, lam):
    adv, out = 0.0, np.zeros(len(r))
    for t in reversed(range(len(r))):
        c = 0.0 if term[t] else 1.0
        adv = r[t] + gamma * c * nv[t] - v[t] + gamma * lam * c * adv
        out[t] = adv
    return out


def test_gae_matches_the_loop_written_out():
    rng = np.random.default_rng(0)
    r, v, nv = (rng.normal(size=12) for _ in range(3))
    term = np.zeros(12, bool)
    term[[4, 11]] = True
    got = ippo.gae(jnp.asarray(r), jnp.asarray(v), jnp.asarray(nv), jnp.asarray(term),
                   jnp.ones(12, bool), 0.9, 0.8)  # fmt: skip
    np.testing.assert_allclose(np.asarray(got), _gae_loop(r, v, nv, term, 0.9, 0.8), rtol=1e-5)


def test_network_sizes_init_and_masked_policy():
    params = ippo.network_init(jax.random.key(0), ippo.IPPOConfig(), LAYOUT)
    conv = params["params"]["Conv_0"]["kernel"]
    assert conv.shape == (2, 2, 2, 1, 64)  # (L, 2x2, 1 -> 64): one network per light
    assert params["params"]["Dense_0"]["kernel"].shape == (2, 2 * 4 * 64, 64)
    assert not np.allclose(conv[0], conv[1])  # independent initialisations
    one = jax.tree.map(lambda x: x[0], params)
    drq = jax.random.uniform(jax.random.key(1), (5, 3, 5))
    logp, value = ippo.policy_value(ippo.IPPOConfig(), LAYOUT, one, drq, np.array([1, 1, 0]))
    assert logp.shape == (5, 3) and value.shape == (5,)
    assert np.all(np.isneginf(np.asarray(logp[:, 2])))
    # policy head gain 1e-2: the initial policy is close to uniform over the valid greens
    np.testing.assert_allclose(np.exp(np.asarray(logp[:, :2])), 0.5, atol=0.02)


def _toy_rollout(key, state, plans, ticks, sims):
    """Light 0 is rewarded for green 1, light 1 for green 0; episodes of 8 steps."""
    k_obs, k_act = jax.random.split(key)
    drq = jax.random.uniform(k_obs, (ticks, sims, 2, 3, 5))
    keys = jax.random.split(k_act, ticks)
    a, lp = jax.vmap(lambda k, x: ippo.act(SMALL, LAYOUT, k, state.params, x, plans.valid))(
        keys, drq
    )
    reward = jnp.stack([(a[..., 0] == 1), (a[..., 1] == 0)], -1).astype(jnp.float32)
    terminal = jnp.broadcast_to((jnp.arange(ticks) % 8 == 7)[:, None], (ticks, sims))
    return ippo.Rollout(drq, a, lp, reward, terminal, jnp.ones((ticks, sims), bool)), drq[-1]


def test_update_moves_each_light_toward_its_own_rewarded_green():
    plans = _plans()
    state = ippo.train_init(jax.random.key(0), SMALL, LAYOUT)
    ticks = SMALL.rollout_ticks(4)
    assert ticks == 16
    update = jax.jit(lambda k, s, r, last: ippo.update(SMALL, LAYOUT, k, s, plans.valid, r, last))
    probe = jax.random.uniform(jax.random.key(9), (64, 2, 3, 5))

    def probs(state):
        def one(p, x, v):
            return jnp.exp(ippo.policy_value(SMALL, LAYOUT, p, x, v)[0]).mean(0)

        return np.asarray(jax.vmap(one, in_axes=(0, 1, 0))(state.params, probe, plans.valid))

    before = probs(state)
    for i in range(15):
        rollout, last = _toy_rollout(jax.random.key(100 + i), state, plans, ticks, 4)
        state, metrics = update(jax.random.key(i), state, rollout, last)
    after = probs(state)
    assert int(state.updates) == 15 and np.isfinite(float(metrics.loss))
    assert after[0, 1] > before[0, 1] + 0.2 and after[1, 0] > before[1, 0] + 0.2
    assert after[0, 2] == 0.0  # light 0's third green is padding: never given mass


def test_greedy_and_controller_pick_a_valid_green():
    plans = _plans(valid=((0, 1, 1), (1, 0, 0)))
    params = ippo.network_init(jax.random.key(3), SMALL, LAYOUT)
    drq = jax.random.uniform(jax.random.key(4), (6, 2, 3, 5))
    g = np.asarray(ippo.greedy(SMALL, LAYOUT, params, drq, plans.valid))
    assert g.shape == (6, 2) and np.all(g[:, 0] > 0) and np.all(g[:, 1] == 0)
    a, lp = ippo.act(SMALL, LAYOUT, jax.random.key(5), params, drq, plans.valid)
    assert np.all(np.asarray(a)[:, 0] > 0) and np.all(np.asarray(a)[:, 1] == 0)
    np.testing.assert_allclose(np.asarray(lp)[:, 1], 0.0, atol=1e-6)  # one valid green: p = 1


def test_checkpoint_round_trip_through_the_controller(tmp_path):
    plans = _plans()
    params = ippo.network_init(jax.random.key(7), SMALL, LAYOUT)
    path = tmp_path / "policy.ckpt"
    path.write_bytes(dqn.checkpoint_to_bytes(SMALL, params, {"layout": layout_meta(LAYOUT)}))
    loaded = ippo.ippo_params(plans, path, SMALL)
    controller = ippo.make_ippo(SMALL, greedy=True)
    sampling = ippo.make_ippo(SMALL)
    obs = LaneObs(phase=np.int32(1), count=np.array([3, 1, 0]), queue=np.array([2, 1, 0]),
                  approach=np.array([1, 0, 0]), wait=np.array([40.0, 5.0, 0.0]),
                  speed=np.zeros(3), bus=np.zeros(3, np.int32),
                  out_queue=np.zeros(1, np.int32))  # fmt: skip
    drq = jnp.stack([drq_norm(obs, plans.lane_mask[light]) for light in range(2)])[None]
    want = np.asarray(ippo.greedy(SMALL, LAYOUT, params, drq, plans.valid))[0]
    for light in range(2):
        p = jax.tree.map(lambda x, light=light: x[light], loaded)
        _, action, trace = controller.step(jax.random.key(0), p, controller.init(p), obs)
        assert int(action) == int(want[light]) and np.isfinite(float(trace.value))
        _, drawn, trace = sampling.step(jax.random.key(light), p, sampling.init(p), obs)
        assert int(drawn) == int(jax.random.categorical(jax.random.key(light), trace.logp))
        assert bool(plans.valid[light, int(drawn)])
    other = _plans(valid=((1, 1), (1, 1)))
    with pytest.raises(ValueError, match="layout"):
        ippo.ippo_params(other, path, SMALL)
    with pytest.raises(ValueError, match="clip_eps"):
        ippo.ippo_params(plans, path, SMALL.replace(clip_eps=0.2))


def test_config_errors_name_the_field(tmp_path):
    cfg, protocol = ippo.load_config()
    assert cfg == ippo.IPPOConfig() and protocol.default_episodes == 1400
    bad = tmp_path / "bad.toml"
    bad.write_text("[ippo]\nclip_epsilon = 0.2\n")
    with pytest.raises(ConfigError, match="clip_epsilon"):
        ippo.load_config(bad)
    with pytest.raises(ConfigError, match="minibatch_size"):
        ippo.IPPOConfig(minibatch_size=2048)
    with pytest.raises(ConfigError, match="gamma"):
        ippo.IPPOConfig(gamma=1.5)


@pytest.mark.parametrize("name", ["cologne1", "cologne8"])
def test_shipped_checkpoint__loads_through_the_registry_and_decides(name):
    from closedloop.training import map_scenario
    from sumo_bridge import signal_plans
    from traffic_control import registry
    from traffic_control.network import plan_arrays

    plans = plan_arrays(signal_plans(map_scenario(name, 0)))
    path = registry.network_checkpoint_path("ippo", name)
    controller, params = registry.make("ippo", plans=plans, checkpoint=path)
    assert controller.name == "ippo" and controller.detection_m == 200.0
    lights, lanes = plans.lane_mask.shape
    rng = np.random.default_rng(0)
    obs = LaneObs(
        phase=np.zeros(lights, np.int32), count=rng.integers(0, 5, (lights, lanes)),
        queue=rng.integers(0, 5, (lights, lanes)), approach=rng.integers(0, 5, (lights, lanes)),
        wait=rng.uniform(0, 100, (lights, lanes)), speed=rng.uniform(0, 30, (lights, lanes)),
        bus=np.zeros((lights, lanes), np.int32),
        out_queue=np.zeros((lights, plans.out_mask.shape[1]), np.int32),
    )  # fmt: skip
    state = jax.vmap(controller.init)(params)
    keys = jax.random.split(jax.random.key(0), lights)
    _, action, trace = jax.jit(jax.vmap(controller.step))(keys, params, state, obs)
    action = np.asarray(action)
    assert action.shape == (lights,) and plans.valid[np.arange(lights), action].all()
    assert np.isneginf(np.asarray(trace.logp)[~plans.valid]).all()
