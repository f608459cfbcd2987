"""aifjax.reductions: the unrolled sums and softmax equal jnp.sum and jax.nn.softmax (values and
gradients), on small axes (unrolled) and long ones (reduced as usual)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aifjax.reductions import UNROLL, small_softmax, small_sum


@pytest.mark.parametrize("shape", [(3, 5, 2), (1, 7), (UNROLL + 3, 4)])
@pytest.mark.parametrize("keepdims", [False, True])
def test_small_sum__equals_jnp_sum_on_every_axis_set(shape, keepdims):
    x = jnp.asarray(np.random.default_rng(0).normal(size=shape))
    for axes in [0, -1, tuple(range(len(shape)))]:
        got = small_sum(x, axes, keepdims=keepdims)
        want = jnp.sum(x, axis=axes, keepdims=keepdims)
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("n", [1, 2, 6, UNROLL + 1])
def test_small_softmax__equals_softmax_and_its_gradient(n):
    x = jnp.asarray(np.random.default_rng(n).normal(size=(4, n)) * 30.0)
    np.testing.assert_allclose(small_softmax(x), jax.nn.softmax(x), rtol=1e-12, atol=1e-15)
    w = jnp.arange(n, dtype=x.dtype)[None, :]
    g1 = jax.grad(lambda v: jnp.sum(small_softmax(v) * w))(x)
    g2 = jax.grad(lambda v: jnp.sum(jax.nn.softmax(v) * w))(x)
    np.testing.assert_allclose(g1, g2, rtol=1e-10, atol=1e-12)


def test_small_sum__no_reduce_op_for_a_small_axis():
    # the point of the module: a small axis is summed by adds, which XLA fuses, not a reduce
    text = jax.jit(lambda x: small_sum(x, 1)).lower(jnp.ones((8, 5))).as_text()
    assert "reduce" not in text
    text = jax.jit(lambda x: small_sum(x, 1)).lower(jnp.ones((8, UNROLL + 1))).as_text()
    assert "reduce" in text
