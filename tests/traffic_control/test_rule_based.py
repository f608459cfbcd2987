"""SPEC 5 rule-based controller against a plain-Python transcription of the published rule."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from traffic_control.rule_based import RuleBasedParams, make_rule_based, make_rule_based_fixed
from traffic_control.types import Observation

KEY = jax.random.key(0)


def _published(counts, buses):
    """SPEC 5 as plain Python; phases as action indices (0 NS, 1 EW)."""
    phase, k = 1, 2
    out = []
    for (n_ns, n_ew), (b_ns, b_ew) in zip(counts, buses, strict=True):
        k += 1
        desired = phase
        if k >= 2:
            if k >= 6:
                desired = 1 - phase
            else:
                s_ns = n_ns + 5 * b_ns
                s_ew = n_ew + 5 * b_ew + 2
                if phase == 0 and s_ew > s_ns:
                    desired = 1
                elif phase == 1 and s_ns > s_ew:
                    desired = 0
        if desired != phase:
            phase, k = desired, 0
        out.append(phase)
    return out


def _run(counts, buses):
    controller = make_rule_based()
    params = RuleBasedParams()
    step = jax.jit(controller.step)
    state = controller.init(params)
    actions = []
    for n, b in zip(counts, buses, strict=True):
        obs = Observation(jnp.asarray(n), jnp.zeros(2), jnp.asarray(b))
        state, action, _ = step(KEY, params, state, obs)
        assert action.dtype == jnp.int32 and action.shape == ()
        actions.append(int(action))
    return actions


ticks = st.lists(
    st.tuples(st.integers(0, 30), st.integers(0, 30), st.integers(0, 3), st.integers(0, 3)),
    min_size=1,
    max_size=40,
)


@settings(max_examples=25, deadline=None)
@given(ticks)
def test_step__matches_published_rule(rows):
    counts = [(r[0], r[1]) for r in rows]
    buses = [(r[2], r[3]) for r in rows]
    assert _run(counts, buses) == _published(counts, buses)


def test_step__forced_switch_after_six_evaluations():
    # EW always much better: after the first switch to EW is impossible, EW holds until k = 6.
    counts = [(0, 50)] * 12
    buses = [(0, 0)] * 12
    actions = _run(counts, buses)
    # starts in EW with k = 2: k = 3, 4, 5 hold EW, k = 6 forces NS; NS holds at k = 1, EW wins
    # at k = 2 and then holds through k = 5 although NS never scores more, until k = 6 forces NS.
    assert actions == [1, 1, 1, 0, 0, 1, 1, 1, 1, 1, 1, 0]


def test_step__bus_bonus_and_main_bonus():
    controller = make_rule_based()
    params = RuleBasedParams()
    state = controller.init(params)
    # S_NS = 3 + 5 = 8, S_EW = 5 + 2 = 7: NS strictly larger, switch.
    obs = Observation(jnp.array([3, 5]), jnp.zeros(2), jnp.array([1, 0]))
    state, action, trace = controller.step(KEY, params, state, obs)
    np.testing.assert_allclose(trace.score, [8.0, 7.0])
    assert int(action) == 0 and bool(trace.switched) and int(state.evals) == 0
    # a tie does not switch: S_NS = 5, S_EW = 3 + 2 = 5 (k would allow it only from k = 2).
    state = state._replace(evals=jnp.asarray(3, jnp.int32))
    obs = Observation(jnp.array([5, 3]), jnp.zeros(2), jnp.array([0, 0]))
    state, action, _ = controller.step(KEY, params, state, obs)
    assert int(action) == 0  # in NS; EW 5 is not strictly larger than NS 5


def test_step__vmap_equals_loop():
    controller = make_rule_based_fixed()
    params = RuleBasedParams()
    rng = np.random.default_rng(1)
    counts = rng.integers(0, 20, (8, 2))
    buses = rng.integers(0, 3, (8, 2))
    states = jax.vmap(lambda _: controller.init(params))(jnp.arange(8))
    obs = Observation(jnp.asarray(counts), jnp.zeros((8, 2)), jnp.asarray(buses))
    keys = jax.random.split(KEY, 8)
    _, batched, _ = jax.vmap(controller.step, in_axes=(0, None, 0, 0))(keys, params, states, obs)
    single = [
        int(
            controller.step(
                KEY, params, controller.init(params), jax.tree.map(lambda x, i=i: x[i], obs)
            )[1]
        )
        for i in range(8)
    ]
    assert batched.tolist() == single


def test_step__bad_shape_names_field():
    controller = make_rule_based()
    params = RuleBasedParams()
    obs = Observation(jnp.array([1, 2, 3]), jnp.zeros(2), jnp.array([0, 0]))
    with pytest.raises(ValueError, match=r"obs\.count"):
        controller.step(KEY, params, controller.init(params), obs)
