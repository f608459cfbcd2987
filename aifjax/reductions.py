"""Sums and softmax over small axes, written as element-wise adds (performance only).

XLA on CPU lowers a reduce over a tiny axis (a belief of 2 to 30 states, a handful of policies)
to a library call of its own (YNNPACK), which at batch costs far more than the arithmetic; the
same sum written as adds of the axis's slices fuses into the element-wise loop around it.
Axes longer than ``UNROLL`` are reduced as usual. Results equal ``jnp.sum`` and
``jax.nn.softmax`` up to the order of the additions.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp

from aifjax.types import Array

UNROLL = 32  # longest axis summed as adds


def small_sum(x: Array, axes: int | Sequence[int], keepdims: bool = False) -> Array:
    """``jnp.sum(x, axes, keepdims=keepdims)``, axes of at most ``UNROLL`` entries unrolled."""
    x = jnp.asarray(x)
    axes = (axes,) if isinstance(axes, int) else tuple(axes)
    for a in sorted({a % x.ndim for a in axes}, reverse=True):
        if x.shape[a] > UNROLL:
            x = jnp.sum(x, axis=a, keepdims=keepdims)
            continue
        parts = [jax.lax.index_in_dim(x, i, a, keepdims=keepdims) for i in range(x.shape[a])]
        x = parts[0]
        for y in parts[1:]:
            x = x + y
    return x


def small_softmax(x: Array) -> Array:
    """``jax.nn.softmax`` over the last axis, its max and sum unrolled when it is small."""
    x = jnp.asarray(x)
    if x.shape[-1] > UNROLL:
        return jax.nn.softmax(x)
    m = x[..., 0]
    for i in range(1, x.shape[-1]):
        m = jnp.maximum(m, x[..., i])
    e = jnp.exp(x - jax.lax.stop_gradient(m)[..., None])
    return e / small_sum(e, -1, keepdims=True)
