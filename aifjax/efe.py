"""Expected free energy over policies.

Two planners, both returning the per-policy components so a caller can build a decision trace:

(a) ``exhaustive_efe`` / ``enumerated_efe``: every action sequence of depth K
    (``enumerate_policies``), scored by G(pi) = sum_t gamma^t g_t with the belief predicted
    through the policy's transitions.
(b) ``aifjax.rollout.greedy_efe``: each first action followed by a greedy continuation to horizon
    H, over a one-step ``ScoreFn``: ``model_score_fn`` (constant pragmatic weights), or one the
    caller writes on ``one_step_efe`` (e.g. with weights carried along the rollout in its aux).

One-step terms for a predicted belief q_a = b @ B_a under joint action a: the expected free
energy split into pragmatic and epistemic value, with the preference P(s) over states (Friston
et al., 2015, Cognitive Neuroscience 6(4); Da Costa et al., 2020, J. Math. Psychol. 99):
  PV_a = sum_f w_f E_{q_af}[log P(s_f)]   (pragmatic value, per-factor weights w_f),
  EV_a = sum_f I(S_f; O_f | q_af)          (epistemic value: expected information gain),
  G_a = -(PV_a + lam EV_a).
Discounting: the t-th step of a policy (t = 0 first) is weighted gamma^t.
Shapes: F factors, S states, A joint actions, P policies, K depth, H horizon.
"""

from __future__ import annotations

import itertools
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import xlogy

from aifjax.epistemic import information_gain
from aifjax.filtering import predict_model
from aifjax.rollout import OneStep, ScoreFn
from aifjax.types import (
    Array,
    CategoricalMITable,
    CategoricalObs,
    EFEComponents,
    GaussianMITable,
    Model,
)

Contraction = Literal["dot", "fused"]
"""How the small per-step contractions are lowered (performance only; results agree to rounding).

"dot": ``einsum`` (a matmul kernel per contraction); fastest once a call is batched (vmap).
"fused": broadcast-multiply-reduce, which XLA fuses with the element-wise work around it; fewer
kernels per step, fastest for a single unbatched call on CPU.
"""


def contract(subscripts: str, x: Array, y: Array, how: Contraction) -> Array:
    """``jnp.einsum(subscripts, x, y)`` for two operands, lowered as a dot or a fused reduction."""
    if how == "dot":
        return jnp.einsum(subscripts, x, y)
    if how != "fused":
        raise ValueError(f"contraction must be 'dot' or 'fused', got {how!r}")
    ins, out = subscripts.split("->")
    lx, ly = ins.split(",")
    letters = "".join(dict.fromkeys(lx + ly))  # union, first-seen order

    def aligned(z: Array, lz: str) -> Array:
        # transpose to the order of ``letters``, then insert size-1 axes for missing letters
        own = [c for c in letters if c in lz]
        z = jnp.transpose(z, [lz.index(c) for c in own])
        return z.reshape([z.shape[own.index(c)] if c in lz else 1 for c in letters])

    prod = aligned(x, lx) * aligned(y, ly)
    summed = tuple(i for i, c in enumerate(letters) if c not in out)
    red = jnp.sum(prod, axis=summed)
    kept = [c for c in letters if c in out]
    return jnp.transpose(red, [kept.index(c) for c in out])


def _predict_all(model: Model, belief: Array, how: Contraction) -> Array:
    return contract("fs,fast->aft", belief, model.transitions, how)  # (A, F, S)


def _information_gain_all(model: Model, q: Array, how: Contraction) -> Array:
    # (A, F) information gain of every predicted factor belief q (A, F, S).
    if isinstance(model.epistemic, GaussianMITable):
        kq = contract("fij,afj->afi", model.epistemic.kernel, q, how)
        pos = q > 0
        return -jnp.sum(jnp.where(pos, q * jnp.log(jnp.where(pos, kq, 1.0)), 0.0), axis=-1)
    if isinstance(model.epistemic, CategoricalMITable) and isinstance(model.obs, CategoricalObs):
        qo = contract("fos,afs->afo", model.obs.matrix, q, how)  # (A, F, O)
        h_qo = -jnp.sum(xlogy(qo, qo), axis=-1)
        return h_qo - jnp.sum(q * model.epistemic.column_entropy[None, :, :], axis=-1)
    per_factor = jax.vmap(information_gain)  # over F
    return jax.vmap(per_factor, in_axes=(None, None, 0))(model.obs, model.epistemic, q)


def one_step_efe(
    model: Model,
    belief: Array,
    weights: Array,
    lam: float | Array,
    how: Contraction = "dot",
) -> tuple[EFEComponents, Array]:
    """One-step PV, EV and G = -(PV + lam EV) of every joint action (see the module docstring).

    Args:
      model: the generative model.
      belief: (F, S) current belief.
      weights: (F,) pragmatic weight of each factor (ones for a plain sum).
      lam: epistemic weight lambda (a float or a () array).
      how: lowering of the contractions (performance only, see ``Contraction``).

    Returns:
      (EFEComponents with (A,) leaves, predicted beliefs (A, F, S)).
    """
    q = _predict_all(model, belief, how)  # (A, F, S)
    lp = model.log_preference[None, :, :]
    pv_af = jnp.sum(jnp.where(q > 0, q * lp, 0.0), axis=-1)  # (A, F)
    ev_af = _information_gain_all(model, q, how)
    pv = jnp.sum(pv_af * weights[None, :], axis=-1)
    ev = jnp.sum(ev_af, axis=-1)
    return EFEComponents(pv=pv, ev=ev, g=-(pv + lam * ev)), q


def model_score_fn(lam: float, how: Contraction = "dot") -> ScoreFn:
    """The ScoreFn of ``one_step_efe`` for ``greedy_efe``, with constant pragmatic weights.

    params = (model, weights (F,)); belief (F, S); aux is unused (pass ``None``).
    """

    def score(params: tuple[Model, Array], belief: Array, aux: None) -> OneStep:
        model, weights = params
        comps, q = one_step_efe(model, belief, weights, lam, how)
        return OneStep(g=comps.g, components=comps, next_belief=q, next_aux=aux)

    return score


def enumerate_policies(num_actions: int, depth: int) -> np.ndarray:
    """All A^K action sequences of depth K, (A^K, K) int32, in lexicographic order."""
    if num_actions < 1 or depth < 1:
        raise ValueError(f"num_actions and depth must be >= 1, got {num_actions}, {depth}")
    rows = list(itertools.product(range(num_actions), repeat=depth))
    return np.asarray(rows, dtype=np.int32).reshape(len(rows), depth)


def policy_efe(
    model: Model, belief: Array, policy: Array, weights: Array, *, gamma: float, lam: float
) -> EFEComponents:
    """EFE of one action sequence (K,): sum_t gamma^t of the one-step terms, scalar leaves."""
    depth = policy.shape[0]
    dtype = belief.dtype
    discounts = jnp.asarray(float(gamma) ** np.arange(depth), dtype=dtype)

    def body(b, xs):
        a, disc = xs
        comps, q = one_step_efe(model, b, weights, lam)
        return q[a], jax.tree.map(lambda c: disc * c[a], comps)

    _, per_step = jax.lax.scan(body, belief, (policy, discounts))
    return jax.tree.map(lambda x: jnp.sum(x, axis=0), per_step)


def exhaustive_efe(
    model: Model,
    belief: Array,
    policies: Array,
    weights: Array,
    *,
    gamma: float,
    lam: float,
) -> EFEComponents:
    """EFE components of every policy (P, K) -> EFEComponents with (P,) leaves."""
    if np.ndim(policies) != 2:
        raise ValueError(f"policies must have shape (P, K), got shape {np.shape(policies)}")
    return jax.vmap(lambda p: policy_efe(model, belief, p, weights, gamma=gamma, lam=lam))(
        jnp.asarray(policies, dtype=jnp.int32)
    )


def enumerated_efe(
    model: Model,
    belief: Array,
    depth: int,
    weights: Array,
    *,
    gamma: float,
    lam: float,
    how: Contraction = "dot",
    first: tuple[EFEComponents, Array] | None = None,
) -> EFEComponents:
    """EFE components of all A^K policies, in ``enumerate_policies(A, K)`` order, (A^K,) leaves.

    Equal to ``exhaustive_efe`` on the full enumeration, computed by expanding the policy tree one
    level at a time so that shared prefixes are scored once (sum_t A^t one-step evaluations
    instead of K A^K). ``first`` may pass ``one_step_efe(model, belief, weights, lam, how)``
    when the caller already has it (it is then not recomputed).
    """
    if int(depth) < 1:
        raise ValueError(f"depth must be >= 1, got {depth}")
    n_act = model.transitions.shape[1]
    beliefs = belief[None]  # (A^t, F, S)
    acc = None
    for t in range(int(depth)):
        if t == 0 and first is not None:
            comps, q = jax.tree.map(lambda x: x[None], first)
        else:
            comps, q = jax.vmap(lambda b: one_step_efe(model, b, weights, lam, how))(beliefs)
        disc = float(gamma) ** t
        step = jax.tree.map(lambda c, d=disc: d * c, comps)  # (A^t, A)
        if acc is not None:
            step = jax.tree.map(lambda c, prev: c + prev[:, None], step, acc)
        acc = jax.tree.map(lambda c: c.reshape(-1), step)  # (A^(t+1),) prefix-major
        beliefs = q.reshape(-1, *q.shape[2:])
    assert acc is not None and acc.g.shape == (n_act ** int(depth),)
    return acc


def expected_trajectory(model: Model, belief: Array, policy: Array) -> Array:
    """Predicted beliefs (K, F, S) along an action sequence (K,), without observations."""

    def body(b, a):
        nb = predict_model(model, b, a)
        return nb, nb

    _, traj = jax.lax.scan(body, belief, policy)
    return traj
