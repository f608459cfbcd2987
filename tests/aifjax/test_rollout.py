"""Greedy rollouts over any ScoreFn and ChoiceFn: the choice rules, prefixes, the cycle check."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aifjax as ax
from aifjax.rollout import _bits, argmin_choice, greedy_rollout


def _previous_choice(scores, memory):
    # A custom ChoiceFn with memory: apply the previous step's argmin, remember this step's.
    return memory, jnp.argmin(scores).astype(jnp.int32)


RULES = {"argmin": argmin_choice, "previous": _previous_choice}


def _scalar_score(params, pos, aux):
    # A generic ScoreFn: the belief is a scalar position, aux counts the steps taken with
    # action 1, and g penalises the distance from a target that moves with aux.
    target = params + 0.5 * aux
    nxt = jnp.stack([pos - 1.0, pos + 1.0])
    return ax.OneStep(
        g=(nxt - target) ** 2,
        components={"d": nxt - target},
        next_belief=nxt,
        next_aux=jnp.stack([aux, aux + 1.0]),
    )


@pytest.mark.parametrize("rule", list(RULES))
def test_greedy_rollout__threads_custom_aux_and_belief(rule):
    cfg = ax.RolloutConfig(horizon=12, discount=0.9)
    lagged = rule == "previous"
    got = jax.jit(
        lambda p, b, x: ax.greedy_efe(_scalar_score, cfg, p, b, x, 2, choose=RULES[rule])
    )(3.0, 0.0, 0.0)
    for first in range(2):
        pos, aux, g, d, acts, prev = 0.0, 0.0, 0.0, 0.0, [], first
        for t in range(12):
            target = 3.0 + 0.5 * aux
            nxt = np.array([pos - 1.0, pos + 1.0])
            gs = (nxt - target) ** 2
            choice = int(np.argmin(gs))
            a = first if t == 0 else (prev if lagged else choice)
            acts.append(a)
            g += 0.9**t * gs[a]
            d += 0.9**t * (nxt[a] - target)
            pos, aux, prev = nxt[a], aux + a, choice
        np.testing.assert_array_equal(got.actions[first], acts)
        np.testing.assert_allclose(got.g[first], g, rtol=1e-12)
        np.testing.assert_allclose(got.components["d"][first], d, rtol=1e-12)


def test_greedy_rollout__choice_rules_differ_and_argmin_is_the_default():
    cfg = ax.RolloutConfig(horizon=12)
    runs = [
        greedy_rollout(_scalar_score, cfg, 3.0, 0.0, 0.0, 0, choose=rule) for rule in RULES.values()
    ]
    assert not np.array_equal(runs[0].actions, runs[1].actions)
    default = greedy_rollout(_scalar_score, cfg, 3.0, 0.0, 0.0, 0)
    np.testing.assert_array_equal(default.actions, runs[0].actions)
    np.testing.assert_array_equal(default.g, runs[0].g)


def _ring_score(params, pos, aux):
    # A finite-state ScoreFn: the belief is a position on a ring of `params` cells, so every
    # greedy rollout ends in an exact cycle (aux counts steps, bounded to stay finite).
    n = params
    nxt = jnp.stack([(pos + 1.0) % n, (pos + 3.0) % n])
    g = jnp.stack([jnp.cos(pos), jnp.sin(2.0 * pos) + 0.1])
    return ax.OneStep(
        g=g,
        components={"pos": nxt, "aux": jnp.stack([aux, aux])},
        next_belief=nxt,
        next_aux=jnp.minimum(jnp.stack([aux + 1.0, aux + 2.0]), 5.0),
    )


def _ring_period(cells, first, lagged, horizon):
    # numpy run of _ring_score: the eventual period of its carry (pos, aux, greedy choice)
    pos, aux, prev, seen = 0.0, 0.0, first, []
    for t in range(horizon):
        g = np.array([np.cos(pos), np.sin(2.0 * pos) + 0.1])
        choice = int(np.argmin(g))
        a = first if t == 0 else (prev if lagged else choice)
        pos = [(pos + 1.0) % cells, (pos + 3.0) % cells][a]
        aux = min([aux + 1.0, aux + 2.0][a], 5.0)
        prev = choice
        seen.append((pos, aux, prev))
    last = seen[-1]
    return next(p for p in range(1, horizon) if seen[-1 - p] == last)


@pytest.mark.parametrize("rule", list(RULES))
@pytest.mark.parametrize("cells", [1, 2, 3, 5, 7])
def test_greedy_rollout__cycle_equals_plain_scan_and_stops_early(cells, rule):
    plain = ax.RolloutConfig(horizon=60, discount=0.97)
    cycled = ax.RolloutConfig(horizon=60, discount=0.97, cycle=8, cycle_from=16)
    lagged = rule == "previous"
    run = jax.jit(greedy_rollout, static_argnums=(0, 1, 7))
    for first in range(2):
        want = run(_ring_score, plain, float(cells), 0.0, 0.0, first, None, RULES[rule])
        got = run(_ring_score, cycled, float(cells), 0.0, 0.0, first, None, RULES[rule])
        np.testing.assert_array_equal(got.actions, want.actions)
        np.testing.assert_allclose(got.g, want.g, rtol=1e-12, atol=1e-12)
        for key in ("pos", "aux"):
            np.testing.assert_allclose(got.components[key], want.components[key], rtol=1e-12)
        assert int(want.scored) == 60
        if 8 % _ring_period(cells, first, lagged, 60) == 0:  # the lag 8 sees periods 1, 2, 4, 8
            assert int(got.scored) in (16, 24, 32)
        else:
            assert int(got.scored) == 60


def test_greedy_rollout__cycle_never_found_scores_every_step():
    # _scalar_score drifts (aux grows without bound): no carry ever repeats
    cfg = ax.RolloutConfig(horizon=30, discount=0.9, cycle=4, cycle_from=8)
    got = ax.greedy_efe(_scalar_score, cfg, 3.0, 0.0, 0.0, 2)
    want = ax.greedy_efe(
        _scalar_score, ax.RolloutConfig(horizon=30, discount=0.9), 3.0, 0.0, 0.0, 2
    )
    np.testing.assert_array_equal(got.scored, [30, 30])
    np.testing.assert_array_equal(got.actions, want.actions)
    np.testing.assert_allclose(got.g, want.g, rtol=1e-12)


@pytest.mark.parametrize("horizon", [1, 3, 9])
def test_greedy_rollout__cycle_with_short_horizons(horizon):
    # horizons below the chunk length: the overshooting steps are not added
    for cycle, start in ((8, 0), (2, 4)):
        cfg = ax.RolloutConfig(horizon=horizon, cycle=cycle, cycle_from=start, unroll=3)
        got = greedy_rollout(_ring_score, cfg, 5.0, 0.0, 0.0, 1)
        want = greedy_rollout(_ring_score, ax.RolloutConfig(horizon=horizon), 5.0, 0.0, 0.0, 1)
        np.testing.assert_array_equal(got.actions, want.actions)
        np.testing.assert_allclose(got.g, want.g, rtol=1e-12)


@pytest.mark.parametrize("cycle", [0, 8])
def test_greedy_rollout__prefix_is_applied_then_greedy(cycle):
    prefix = jnp.asarray([1, 1, 0], jnp.int32)
    cfg = ax.RolloutConfig(horizon=12, discount=0.9, cycle=cycle)
    got = greedy_rollout(_scalar_score, cfg, 3.0, 0.0, 0.0, prefix, choose=_previous_choice)
    pos, aux, g, acts, prev = 0.0, 0.0, 0.0, [], 1
    for t in range(12):
        target = 3.0 + 0.5 * aux
        nxt = np.array([pos - 1.0, pos + 1.0])
        gs = (nxt - target) ** 2
        a = int(prefix[t]) if t < 3 else prev
        acts.append(a)
        g += 0.9**t * gs[a]
        pos, aux, prev = nxt[a], aux + a, int(np.argmin(gs))
    np.testing.assert_array_equal(got.actions, acts)
    np.testing.assert_allclose(got.g, g, rtol=1e-12)
    with pytest.raises(ValueError, match=r"prefix of 1\.\.12"):
        greedy_rollout(_scalar_score, cfg, 3.0, 0.0, 0.0, jnp.zeros(13, jnp.int32))


def test_rollout_config__rejects_bad_values():
    with pytest.raises(ValueError, match="horizon"):
        ax.RolloutConfig(horizon=0)
    with pytest.raises(ValueError, match="discount"):
        ax.RolloutConfig(discount=1.5)
    with pytest.raises(ValueError, match="cycle must be >= 0"):
        ax.RolloutConfig(cycle=-1)
    with pytest.raises(ValueError, match="cycle_from must be >= 0"):
        ax.RolloutConfig(cycle=4, cycle_from=-2)


def test_cycle_check__compares_bit_patterns():
    x = (jnp.array([1.0, -0.0]), jnp.array([1 + 2j]), jnp.array([True]), jnp.int32(-3))
    same = (jnp.array([1.0, -0.0]), jnp.array([1 + 2j]), jnp.array([True]), jnp.int32(-3))
    signed_zero = (jnp.array([1.0, 0.0]), *x[1:])
    imag = (x[0], jnp.array([1 + 3j]), *x[2:])
    nan = (jnp.array([jnp.nan, 0.0]), *x[1:])
    assert bool(jnp.all(_bits(x) == _bits(same)))
    assert not bool(jnp.all(_bits(x) == _bits(signed_zero)))
    assert not bool(jnp.all(_bits(x) == _bits(imag)))
    assert bool(jnp.all(_bits(nan) == _bits(nan)))  # a NaN carry repeats like any other
