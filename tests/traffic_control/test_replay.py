"""`replay`: a scan of recorded observations through a controller, with masked ticks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from traffic_control.replay import replay
from traffic_control.rule_based import RuleBasedParams, make_rule_based
from traffic_control.types import Observation


def _obs(counts, buses):
    counts, buses = np.asarray(counts), np.asarray(buses)
    return Observation(jnp.asarray(counts), jnp.zeros(counts.shape), jnp.asarray(buses))


def test_replay__equals_loop_of_steps_and_skips_invalid_ticks():
    controller = make_rule_based()
    params = RuleBasedParams()
    rng = np.random.default_rng(0)
    counts, buses = rng.integers(0, 20, (12, 2)), rng.integers(0, 3, (12, 2))
    valid = np.ones(12, bool)
    valid[[3, 7, 8]] = False
    actions, traces = jax.jit(lambda o, v: replay(jax.random.key(0), controller, params, o, v))(
        _obs(counts, buses), jnp.asarray(valid)
    )
    state = controller.init(params)
    expected = []
    for t in np.nonzero(valid)[0]:
        state, a, _ = controller.step(jax.random.key(0), params, state, _obs(counts[t], buses[t]))
        expected.append(int(a))
    assert np.asarray(actions)[valid].tolist() == expected
    assert traces.score.shape == (12, 2)


def test_replay__bad_shape_names_field():
    controller = make_rule_based()
    obs = _obs(np.zeros((5, 2), int), np.zeros((5, 2), int))._replace(co2=jnp.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"observations\.co2"):
        replay(jax.random.key(0), controller, RuleBasedParams(), obs, jnp.ones(5, bool))
