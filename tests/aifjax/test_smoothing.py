"""aifjax.smoothing: forward-backward over a window against brute-force enumeration."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aifjax.filtering import infer_states, predict
from aifjax.learning import learn_model_transitions
from aifjax.smoothing import learn_transitions_smoothed, smooth
from tests.aifjax.randmodels import random_categorical_model

_MODEL, _RAW = random_categorical_model(np.random.default_rng(0), f=2, s=3, o=4, a=2)
_OBS = jnp.asarray([[1, 3], [0, 2], [2, 2], [3, 0]], jnp.int32)
_ACTS = jnp.asarray([1, 0, 1], jnp.int32)


def _brute(f):
    mat, trans, init = _RAW["matrix"][f], _RAW["transitions"][f], _RAW["initial"][f]
    t_len, s = 4, 3
    joint = np.zeros((s,) * t_len)
    for seq in itertools.product(range(s), repeat=t_len):
        p = init[seq[0]] * mat[_OBS[0, f], seq[0]]
        for t in range(1, t_len):
            p *= trans[_ACTS[t - 1], seq[t - 1], seq[t]] * mat[_OBS[t, f], seq[t]]
        joint[seq] = p
    joint /= joint.sum()
    marg = np.stack(
        [joint.sum(axis=tuple(a for a in range(t_len) if a != t)) for t in range(t_len)]
    )
    pairs = np.stack(
        [
            joint.sum(axis=tuple(a for a in range(t_len) if a not in (t, t + 1)))
            for t in range(t_len - 1)
        ]
    )
    return marg, pairs


def test_smooth__matches_brute_force_enumeration():
    out = smooth(_MODEL, _MODEL.initial, _OBS, _ACTS)
    for f in range(2):
        marg, pairs = _brute(f)
        np.testing.assert_allclose(out.marginals[:, f], marg, atol=1e-12)
        np.testing.assert_allclose(out.pairs[:, f], pairs, atol=1e-12)
    # the forward pass is the online filter
    belief = _MODEL.initial
    for t in range(4):
        post = infer_states(_MODEL, belief, _OBS[t])
        np.testing.assert_allclose(out.filtered[t], post, atol=1e-12)
        if t < 3:
            belief = predict(_MODEL, post, _ACTS[t])
    np.testing.assert_allclose(out.marginals[-1], out.filtered[-1])


def test_smooth__jit_equals_eager_and_vmap_equals_loop():
    obs = jnp.stack([_OBS, _OBS[::-1], _OBS[:, ::-1]])
    eager = [smooth(_MODEL, _MODEL.initial, o, _ACTS) for o in obs]
    batched = jax.vmap(lambda o: smooth(_MODEL, _MODEL.initial, o, _ACTS))(obs)
    jitted = jax.jit(lambda o: smooth(_MODEL, _MODEL.initial, o, _ACTS))
    for i, e in enumerate(eager):
        for x, y, z in zip(
            e, jax.tree.map(lambda v, i=i: v[i], batched), jitted(obs[i]), strict=True
        ):
            np.testing.assert_allclose(x, y, atol=1e-14)
            np.testing.assert_allclose(x, z, atol=1e-14)


def test_learn_transitions_smoothed__equals_online_steps_on_the_pairs():
    out = smooth(_MODEL, _MODEL.initial, _OBS, _ACTS)
    p_b = _MODEL.transitions * 2.0
    got = learn_transitions_smoothed(p_b, out.pairs, _ACTS, lr=0.5, forget=0.9)
    want = p_b
    for t in range(3):
        onehot = jax.nn.one_hot(_ACTS[t], 2)
        want = 0.9 * want + 0.5 * onehot[None, :, None, None] * out.pairs[t][:, None]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    # with a product of filtered marginals in place of the pairs it is the online update
    fil = out.filtered
    prods = jnp.einsum("tfi,tfj->tfij", fil[:-1], fil[1:])
    online = p_b
    for t in range(3):
        online = learn_model_transitions(online, fil[t], fil[t + 1], _ACTS[t])
    np.testing.assert_allclose(learn_transitions_smoothed(p_b, prods, _ACTS), online, rtol=1e-12)


def test_bad_shapes__name_the_field():
    with pytest.raises(ValueError, match="actions"):
        smooth(_MODEL, _MODEL.initial, _OBS, _ACTS[:2])
    with pytest.raises(ValueError, match="prior"):
        smooth(_MODEL, _MODEL.initial[0], _OBS, _ACTS)
    with pytest.raises(ValueError, match="pairs"):
        learn_transitions_smoothed(_MODEL.transitions, jnp.ones((3, 2, 2, 2)), _ACTS)
