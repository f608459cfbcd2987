"""Greedy rollouts: a first action (or an action prefix) followed by a greedy continuation.

Instead of enumerating all A^H policies (``aifjax.efe``), each first action is followed by one
branch of the policy tree: every later step takes the action that a rule picks from that step's
one-step scores (by default the least: a greedy, depth-one search; cf. the recursive tree search
of sophisticated inference, Friston et al., 2021, Neural Computation 33(3)). ``greedy_rollout``
is a ``lax.scan`` of length H over any one-step ``ScoreFn`` (e.g. ``aifjax.efe.model_score_fn``:
G = -(PV + lambda EV)) and any ``ChoiceFn``; ``greedy_efe`` runs it from every first action.
``RolloutConfig.cycle`` stops scoring once the carry repeats bit for bit and finishes the
discounted sums from the cached steps. Discounting: the t-th step (t = 0 first) is weighted
discount^t. Shapes: A actions, H horizon.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aifjax.types import Array

PyTree = Any


class OneStep(NamedTuple):
    """What a one-step scoring function returns; every leaf has a leading (A,) axis."""

    g: Array  # (A,) score to minimise (accumulated by the rollout, drives the greedy choice)
    components: PyTree  # leaves (A, ...) accumulated with the same discount (e.g. EFETerms)
    next_belief: PyTree  # leaves (A, ...) the belief after taking each action
    next_aux: PyTree  # leaves (A, ...) the auxiliary carry after taking each action


ScoreFn = Callable[[PyTree, PyTree, PyTree], OneStep]
"""score_fn(params, belief, aux) -> OneStep. Must be a pure function of its arguments."""

ChoiceFn = Callable[[Array, Array], tuple[Array, Array]]
"""choose(scores (A,), memory () int32) -> (action () int32, memory () int32).

The greedy continuation's rule: at every step after the first action (or prefix) the rollout
applies ``action``; ``memory`` is carried to the next step (it starts as the first action). It
must be a pure function of its arguments; the memory is part of the carry that
``RolloutConfig.cycle`` compares."""


def argmin_choice(scores: Array, memory: Array) -> tuple[Array, Array]:
    """The default ``ChoiceFn``: the action of least one-step score (ties to the lowest index),
    which is also what is remembered."""
    del memory
    choice = jnp.argmin(scores).astype(jnp.int32)
    return choice, choice


class Rollout(NamedTuple):
    """A greedy rollout from one first action (or, from ``greedy_efe``, with a leading (A,))."""

    g: Array  # () sum_t discount^t g_t[a_t]
    components: PyTree  # discounted sums of the chosen actions' components
    actions: Array  # (H,) int32 action applied at each step (actions[0] = the first action)
    scored: Array  # () int32 steps scored: H, or fewer where ``RolloutConfig.cycle`` ended it


@dataclass(frozen=True)
class RolloutConfig:
    """Structure of a greedy rollout (static: closed over or passed as a static argument).

    horizon: H, number of scored steps (the first action's step included).
    discount: step t is weighted discount^t (``gamma`` is the policy precision elsewhere).
    unroll: ``lax.scan`` unroll factor (performance only).
    cycle: 0 (off) or a lag Q >= 1: once the carry (belief, aux, greedy choice) equals, bit for
      bit, the carry Q steps earlier (a cycle whose period divides Q: 1, 2, 4 or 8 for Q = 8),
      the remaining steps are not scored: their discounted sums come from the Q cached steps (a
      pure ``score_fn`` is a function of the carry, so the steps would repeat exactly; the sums
      agree with the plain scan to rounding, ~1e-15 relative, as they are added in another
      order, and the actions exactly). A rollout that never repeats is scored to H. Beliefs
      driven by fixed transition matrices typically settle into such a cycle long before a long
      horizon.
    cycle_from: with ``cycle``, the first check comes after this many steps (at least
      C = max(cycle, unroll)), later ones every C steps; steps before the first check run as
      the plain scan, which is cheaper per step.
    """

    horizon: int = 500
    discount: float = 0.99
    unroll: int = 1
    cycle: int = 0
    cycle_from: int = 0

    def __post_init__(self) -> None:
        if int(self.horizon) < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon}")
        if not 0.0 < float(self.discount) <= 1.0:
            raise ValueError(f"discount must lie in (0, 1], got {self.discount}")
        if int(self.unroll) < 1:
            raise ValueError(f"unroll must be >= 1, got {self.unroll}")
        if int(self.cycle) < 0:
            raise ValueError(f"cycle must be >= 0 (0 = off), got {self.cycle}")
        if int(self.cycle_from) < 0:
            raise ValueError(f"cycle_from must be >= 0, got {self.cycle_from}")


def _take(tree: PyTree, onehot: Array) -> PyTree:
    # Select slice a of every (A, ...) leaf as a one-hot masked sum: it fuses with the
    # element-wise work around it, where a dynamic gather would not. Exact, also for -inf leaves
    # (the mask selects, it does not multiply).
    def pick(x: Array) -> Array:
        mask = onehot.reshape(onehot.shape + (1,) * (x.ndim - 1))
        return jnp.sum(jnp.where(mask, x, jnp.zeros((), x.dtype)), axis=0)

    return jax.tree.map(pick, tree)


def greedy_rollout(
    score_fn: ScoreFn,
    config: RolloutConfig,
    params: PyTree,
    belief: PyTree,
    aux: PyTree,
    first_action: Array,
    discounts: Array | None = None,
    choose: ChoiceFn = argmin_choice,
) -> Rollout:
    """Score ``first_action`` followed by a greedy continuation, as a ``lax.scan`` of length H.

    At each step t: s = score_fn(params, b_t, aux_t) and (c_t, m_t) = choose(s.g, m_{t-1}) with
    m_{-1} the first action; the applied action a_t is ``first_action`` at t = 0 and c_t after;
    G += discount^t s.g[a_t]; components accumulate the same way; b_{t+1} = s.next_belief[a_t],
    aux_{t+1} = s.next_aux[a_t]. ``first_action`` may also be a prefix (K,) of actions, applied
    at steps 0..K-1 (K <= H). ``discounts`` (H,) replaces discount^t where the discount is a traced
    model leaf. ``choose``: the continuation's rule (``ChoiceFn``; default ``argmin_choice``).
    """
    prefix = jnp.asarray(first_action, dtype=jnp.int32).reshape(-1)
    k = prefix.shape[0]
    if not 1 <= k <= config.horizon:
        raise ValueError(
            f"first_action: expected one action or a prefix of 1..{config.horizon} (the horizon)"
            f" actions, got shape {jnp.shape(first_action)}"
        )
    probe = jax.eval_shape(score_fn, params, belief, aux)
    dtype = probe.g.dtype
    if discounts is None:
        # discount ** t in float64 numpy, then cast: the same discounts at every precision.
        discounts = jnp.asarray(float(config.discount) ** np.arange(config.horizon), dtype=dtype)
    elif jnp.shape(discounts) != (config.horizon,):
        raise ValueError(
            f"discounts must have shape ({config.horizon},) (the horizon), "
            f"got {jnp.shape(discounts)}"
        )
    steps = jnp.arange(config.horizon, dtype=jnp.int32)
    # g and every component leaf are accumulated as one packed (N,) vector: one fused
    # multiply-add per step instead of one per leaf.
    leaves, treedef = jax.tree.flatten(probe.components)
    shapes = [x.shape[1:] for x in leaves]
    sizes = [int(np.prod(sh, dtype=np.int64)) for sh in shapes]
    offsets = np.cumsum([1, *sizes])

    def pack(g: Array, comps: PyTree) -> Array:
        flat = [g.reshape(g.shape[0], 1)]
        flat += [x.reshape(x.shape[0], -1).astype(dtype) for x in jax.tree.leaves(comps)]
        return jnp.concatenate(flat, axis=1)  # (A, N)

    def step(carry: tuple, t: Array) -> tuple[tuple, Array, Array]:
        # one scored step: (b_t, aux_t, choice memory) -> the next carry, a_t, packed values
        b, x, memory = carry
        s = score_fn(params, b, x)
        greedy, memory = choose(s.g, memory)
        a = jnp.where(t < k, prefix[jnp.minimum(t, k - 1)], greedy)
        onehot = jnp.arange(s.g.shape[0], dtype=jnp.int32) == a
        value = _take(pack(s.g, s.components), onehot)
        memory = jnp.asarray(memory, jnp.int32)
        return (_take(s.next_belief, onehot), _take(s.next_aux, onehot), memory), a, value

    def body(carry, xs):
        c, acc = carry
        t, disc = xs
        c, a, value = step(c, t)
        return (c, acc + disc * value), a

    init = ((belief, aux, prefix[0]), jnp.zeros((int(offsets[-1]),), dtype))
    if int(config.cycle) > 0:
        acc, actions, scored = _cycled_scan(step, body, init, discounts, config, k)
    else:
        (_, acc), actions = jax.lax.scan(body, init, (steps, discounts), unroll=int(config.unroll))
        scored = jnp.int32(config.horizon)
    comp_leaves = [
        acc[int(lo) : int(hi)].reshape(sh).astype(x.dtype)
        for lo, hi, sh, x in zip(offsets[:-1], offsets[1:], shapes, leaves, strict=True)
    ]
    comps = jax.tree.unflatten(treedef, comp_leaves)
    return Rollout(g=acc[0], components=comps, actions=actions, scored=scored)


def _bits(tree: PyTree) -> Array:
    """Every leaf's elements as one flat uint64 vector of their bit patterns (floats bitcast,
    so NaN equals itself and -0.0 differs from +0.0): carries compare equal iff identical."""

    def leaf(a: Array) -> Array:
        a = jnp.asarray(a)
        if a.dtype.kind == "c":
            a = jnp.stack([jnp.real(a), jnp.imag(a)])
        if a.dtype == jnp.bool_:
            a = a.astype(jnp.uint8)
        elif a.dtype.kind in "fi":
            a = jax.lax.bitcast_convert_type(a, jnp.dtype(f"uint{8 * a.dtype.itemsize}"))
        return a.reshape(-1).astype(jnp.uint64)

    return jnp.concatenate([leaf(a) for a in jax.tree.leaves(tree)])


def _cycled_scan(step, body, init: tuple, discounts: Array, config: RolloutConfig, forced: int):
    """The rollout's scan with ``RolloutConfig.cycle``: (acc, actions (H,), steps scored).

    The plain scan (``body``) runs to the first check, then chunks of C = max(Q, unroll) steps
    run in a ``while_loop`` (steps past H are not added) until the carry after a chunk equals, bit
    for bit, the carry Q steps earlier (and after the `forced` prefix steps). The steps left then
    repeat the last Q values in turn: the sum adds each once, weighted by the discounts of its
    steps (a stride-Q suffix sum of the discounts)."""
    horizon, lag = int(config.horizon), int(config.cycle)
    c = max(lag, int(config.unroll))
    head = max(0, min(int(config.cycle_from), horizon) - c)  # plain steps before the first chunk
    disc = jnp.concatenate([discounts, jnp.zeros((c,), discounts.dtype)])
    steps = jnp.arange(head, dtype=jnp.int32)
    (carry, acc), head_actions = jax.lax.scan(
        body, init, (steps, discounts[:head]), unroll=int(config.unroll)
    )

    def chunk(t0, carry, acc, acts):
        def inner(cs, k):
            cy, a_acc = cs
            t = t0 + k
            cy, a, value = step(cy, t)
            a_acc = jnp.where(t < horizon, a_acc + disc[t] * value, a_acc)
            return (cy, a_acc), (cy, a, value)

        (end, acc), (carries, a_s, values) = jax.lax.scan(
            inner, (carry, acc), jnp.arange(c, dtype=jnp.int32), unroll=c
        )
        acts = jax.lax.dynamic_update_slice(acts, a_s, (t0,))
        # the carry Q steps before the chunk's end (the chunk's input when Q = C)
        before = carry if lag == c else jax.tree.map(lambda z: z[c - 1 - lag], carries)
        same = jnp.all(_bits(end) == _bits(before))
        found = same & (t0 + c - lag >= forced) & (t0 + c < horizon)
        return (t0 + c, end, acc, acts, found, values[c - lag :], a_s[c - lag :])

    acts = jnp.zeros((horizon + c,), jnp.int32).at[:head].set(head_actions)
    state = chunk(jnp.int32(head), carry, acc, acts)  # rows that repeat by then skip the loop
    state = jax.lax.while_loop(lambda s: ~s[4] & (s[0] < horizon), lambda s: chunk(*s[:4]), state)
    t_end, _, acc, acts, found, cached, cached_a = state
    # the cached value j recurs at steps t_end + j, t_end + j + Q, ... < H
    m = -(-(horizon + c) // lag) * lag
    blocks = jnp.pad(disc, (0, m - horizon - c)).reshape(m // lag, lag)
    suffix = jax.lax.cumsum(blocks, axis=0, reverse=True).reshape(m)  # sum_k disc[t + k Q]
    j = jnp.arange(lag, dtype=jnp.int32)
    weight = suffix[jnp.minimum(t_end + j, m - 1)]
    used = t_end + j < horizon
    tail = jnp.sum(jnp.where(used[:, None], weight[:, None] * cached, 0.0), axis=0)
    acc = jnp.where(found, acc + tail, acc)
    t = jnp.arange(horizon, dtype=jnp.int32)
    actions = jnp.where(t >= t_end, cached_a[jnp.maximum(t - t_end, 0) % lag], acts[:horizon])
    return acc, actions, jnp.minimum(t_end, horizon)


def greedy_efe(
    score_fn: ScoreFn,
    config: RolloutConfig,
    params: PyTree,
    belief: PyTree,
    aux: PyTree,
    num_actions: int,
    discounts: Array | None = None,
    choose: ChoiceFn = argmin_choice,
) -> Rollout:
    """``greedy_rollout`` for every first action 0..A-1; every leaf gains a leading (A,) axis."""
    firsts = jnp.arange(num_actions, dtype=jnp.int32)

    def one(a: Array) -> Rollout:
        return greedy_rollout(score_fn, config, params, belief, aux, a, discounts, choose)

    run = jax.vmap(one, in_axes=0)
    return run(firsts)
