"""The network baselines against numpy, and the P-phase rule against the paper's two-phase rule."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from traffic_control import baselines as B
from traffic_control import rule_based
from traffic_control.network import LaneObs, PhasePlan, first_best
from traffic_control.rule_based import RuleBasedParams
from traffic_control.types import Observation

KEY = jax.random.key(0)


def _plan(inbound, outbound=None, choosable=None, main=None):
    inbound = np.asarray(inbound, float)
    p, n = inbound.shape
    outbound = np.zeros((p, 1)) if outbound is None else np.asarray(outbound, float)
    return PhasePlan(
        inbound=inbound,
        outbound=outbound,
        valid=np.ones(p, bool),
        choosable=np.ones(p, bool) if choosable is None else np.asarray(choosable),
        lane_mask=np.ones(n, bool),
        out_mask=np.ones(outbound.shape[1], bool),
        main=np.zeros(p) if main is None else np.asarray(main, float),
    )


def _obs(queue, approach=None, out_queue=(0.0,), count=None, bus=None, phase=0):
    queue = np.asarray(queue, float)
    zeros = np.zeros_like(queue)
    return LaneObs(
        phase=np.int32(phase),
        count=queue if count is None else np.asarray(count, float),
        queue=queue,
        approach=zeros if approach is None else np.asarray(approach, float),
        wait=zeros,
        speed=zeros,
        bus=zeros if bus is None else np.asarray(bus, float),
        out_queue=np.asarray(out_queue, float),
    )


def test_max_pressure__queue_in_minus_queue_out_first_best_wins():
    plan = _plan([[1, 0, 1], [0, 2, 0], [1, 1, 0]], outbound=[[1, 0], [0, 0], [0, 1]])
    obs = _obs([3.0, 2.0, 1.0], approach=[9.0, 9.0, 9.0], out_queue=[4.0, 1.0])
    c = B.make_max_pressure()
    _, action, trace = c.step(KEY, plan, c.init(plan), obs)
    np.testing.assert_allclose(trace.score, [3 + 1 - 4, 4, 3 + 2 - 1])
    assert int(action) == 1  # 4 ties with 4: the first wins


def test_greedy__wave_counts_approaching_vehicles_and_respects_choosable():
    plan = _plan([[1, 0], [0, 1]], choosable=[True, False])
    c = B.make_greedy()
    _, action, trace = c.step(KEY, plan, c.init(plan), _obs([0.0, 1.0], approach=[1.0, 5.0]))
    np.testing.assert_allclose(trace.score, [1.0, 6.0])
    assert int(action) == 0  # action 1 is not reachable through RESCO's valid_acts


def test_first_best__ties_go_to_the_first_masked_action():
    assert int(first_best(jnp.array([1.0, 5.0, 5.0]), jnp.array([True, True, True]))) == 1
    assert int(first_best(jnp.array([9.0, 5.0, 5.0]), jnp.array([False, True, True]))) == 1


def test_random__uniform_over_valid_actions_and_keyed():
    plan = _plan(np.eye(3))._replace(valid=np.array([True, True, False]))
    c = B.make_random()
    step = jax.jit(jax.vmap(lambda k: c.step(k, plan, c.init(plan), _obs([0.0] * 3))[1]))
    actions = np.asarray(step(jax.random.split(KEY, 4000)))
    counts = np.bincount(actions, minlength=3)
    assert counts[2] == 0 and abs(counts[0] - counts[1]) < 250
    again = np.asarray(step(jax.random.split(KEY, 4000)))
    np.testing.assert_array_equal(actions, again)


def test_fixed_time__reports_the_current_green():
    c = B.make_fixed_time()
    plan = _plan(np.eye(2))
    assert c.light_policy == "program"
    assert int(c.step(KEY, plan, c.init(plan), _obs([1.0, 1.0], phase=1))[1]) == 1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rule_based_net__two_phases_is_the_papers_rule(seed):
    rng = np.random.default_rng(seed)
    rule = RuleBasedParams()
    # lane 0 = NS, lane 1 = EW; the EW green (action 1) is the main road's
    params = B.RuleNetParams(plan=_plan(np.eye(2), main=[0.0, rule.main_bonus]), rule=rule)
    net = B.make_rule_based_net()
    net_state = net.init(params)._replace(phase=jnp.int32(1))  # the paper starts on EW green
    paper_state = rule_based.init(rule)
    for _ in range(200):
        count = rng.integers(0, 12, 2).astype(float)
        bus = rng.integers(0, 2, 2).astype(float)
        net_state, a, _ = net.step(KEY, params, net_state, _obs(count, count=count, bus=bus))
        paper_state, b, _ = rule_based.step(KEY, rule, paper_state, Observation(count, count, bus))
        assert int(a) == int(b)


def test_baselines__vmap_over_lights_equals_the_loop():
    plans = [_plan([[1, 0], [0, 1]]), _plan([[0, 1], [1, 1]])]
    stacked = PhasePlan(*(np.stack(x) for x in zip(*plans, strict=True)))
    obs = [_obs([2.0, 1.0]), _obs([1.0, 3.0])]
    stacked_obs = LaneObs(*(np.stack(x) for x in zip(*obs, strict=True)))
    c = B.make_max_pressure()
    keys = jax.random.split(KEY, 2)
    _, actions, _ = jax.vmap(c.step, in_axes=(0, 0, None, 0))(
        keys, stacked, B.Stateless(), stacked_obs
    )
    loop = [
        int(c.step(k, p, B.Stateless(), o)[1]) for k, p, o in zip(keys, plans, obs, strict=True)
    ]
    assert list(np.asarray(actions)) == loop
