"""Expected free energy over policies.

Two planners, both returning the per-policy components so a caller can build a decision trace:

(a) ``exhaustive_efe`` / ``enumerated_efe``: every action sequence of depth K
    (``aifjax.policy.enumerate_policies``), scored by G(pi) = sum_t discount^t g_t with the
    belief predicted through the policy's transitions.
(b) ``aifjax.rollout.greedy_efe``: each first action followed by a greedy continuation to horizon
    H, over a one-step ``ScoreFn``: ``model_score_fn`` (constant pragmatic weights), or one the
    caller writes on ``one_step_efe`` (e.g. with weights carried along the rollout in its aux).

One-step terms for a predicted belief q_a = b @ B_a under joint action a: the expected free
energy split into pragmatic and epistemic value, with the preference P(s) over states (Friston
et al., 2015, Cognitive Neuroscience 6(4); Da Costa et al., 2020, J. Math. Psychol. 99):
  utility_a   = sum_f w_f E_{q_af}[log P(s_f)]   (pragmatic value, per-factor weights w_f),
  info_gain_a = sum_f I(S_f; O_f | q_af)          (epistemic value: expected information gain),
  G_a = -(utility_a + lam info_gain_a),
returned as ``EFETerms`` (novelty None: these planners learn no parameters). The information
gain's tables (``aifjax.epistemic.mi_tables``) are derived from the model: computed once per
planner call, or passed as ``table`` by a caller that scores many steps.
Discounting: the t-th step of a policy (t = 0 first) is weighted discount^t.
Shapes: F factors, S states, A joint actions, P policies, K depth, H horizon.
"""

from __future__ import annotations

from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import xlogy

from aifjax.epistemic import information_gain, mi_tables
from aifjax.filtering import predict
from aifjax.rollout import OneStep, ScoreFn
from aifjax.types import (
    Array,
    CategoricalMITable,
    CategoricalObs,
    EFETerms,
    GaussianMITable,
    MITable,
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


def _information_gain_all(model: Model, table: MITable, q: Array, how: Contraction) -> Array:
    # (A, F) information gain of every predicted factor belief q (A, F, S).
    if isinstance(table, GaussianMITable):
        kq = contract("fij,afj->afi", table.kernel, q, how)
        pos = q > 0
        return -jnp.sum(jnp.where(pos, q * jnp.log(jnp.where(pos, kq, 1.0)), 0.0), axis=-1)
    if isinstance(table, CategoricalMITable) and isinstance(model.obs, CategoricalObs):
        qo = contract("fos,afs->afo", model.obs.matrix, q, how)  # (A, F, O)
        h_qo = -jnp.sum(xlogy(qo, qo), axis=-1)
        return h_qo - jnp.sum(q * table.column_entropy[None, :, :], axis=-1)
    per_factor = jax.vmap(information_gain)  # over F
    return jax.vmap(per_factor, in_axes=(None, None, 0))(model.obs, table, q)


def one_step_efe(
    model: Model,
    belief: Array,
    weights: Array,
    lam: float | Array,
    how: Contraction = "dot",
    *,
    table: MITable | None = None,
) -> tuple[EFETerms, Array]:
    """One-step utility, information gain and G = -(utility + lam info_gain) of every joint action
    (see the module docstring).

    Args:
      model: the generative model.
      belief: (F, S) current belief.
      weights: (F,) pragmatic weight of each factor (ones for a plain sum).
      lam: epistemic weight lambda (a float or a () array).
      how: lowering of the contractions (performance only, see ``Contraction``).
      table: the information-gain tables ``aifjax.epistemic.mi_tables(model.obs, estimator)``;
        None computes them here (the "kl" estimator). Pass them when scoring many steps.

    Returns:
      (EFETerms with (A,) leaves, predicted beliefs (A, F, S)).
    """
    if table is None:
        table = mi_tables(model.obs)
    q = _predict_all(model, belief, how)  # (A, F, S)
    lp = model.log_preference[None, :, :]
    pv_af = jnp.sum(jnp.where(q > 0, q * lp, 0.0), axis=-1)  # (A, F)
    ev_af = _information_gain_all(model, table, q, how)
    pv = jnp.sum(pv_af * weights[None, :], axis=-1)
    ev = jnp.sum(ev_af, axis=-1)
    return EFETerms(utility=pv, info_gain=ev, g=-(pv + lam * ev)), q


def model_score_fn(lam: float, how: Contraction = "dot") -> ScoreFn:
    """The ScoreFn of ``one_step_efe`` for ``greedy_efe``, with constant pragmatic weights.

    params = (model, weights (F,), table): table from ``aifjax.epistemic.mi_tables`` (computed
    once, outside the rollout's scan), or None to derive it at every step; belief (F, S); aux is
    unused (pass ``None``).
    """

    def score(params: tuple[Model, Array, MITable | None], belief: Array, aux: None) -> OneStep:
        model, weights, table = params
        comps, q = one_step_efe(model, belief, weights, lam, how, table=table)
        return OneStep(g=comps.g, components=comps, next_belief=q, next_aux=aux)

    return score


def policy_efe(
    model: Model,
    belief: Array,
    policy: Array,
    weights: Array,
    *,
    discount: float,
    lam: float,
    table: MITable | None = None,
) -> EFETerms:
    """EFE of one action sequence (K,): sum_t discount^t of the one-step terms, scalar leaves."""
    depth = policy.shape[0]
    dtype = belief.dtype
    discounts = jnp.asarray(float(discount) ** np.arange(depth), dtype=dtype)
    table = mi_tables(model.obs) if table is None else table

    def body(b, xs):
        a, disc = xs
        comps, q = one_step_efe(model, b, weights, lam, table=table)
        return q[a], jax.tree.map(lambda c: disc * c[a], comps)

    _, per_step = jax.lax.scan(body, belief, (policy, discounts))
    return jax.tree.map(lambda x: jnp.sum(x, axis=0), per_step)


def exhaustive_efe(
    model: Model,
    belief: Array,
    policies: Array,
    weights: Array,
    *,
    discount: float,
    lam: float,
    table: MITable | None = None,
) -> EFETerms:
    """EFE terms of every policy (P, K) -> EFETerms with (P,) leaves."""
    if np.ndim(policies) != 2:
        raise ValueError(f"policies must have shape (P, K), got shape {np.shape(policies)}")
    table = mi_tables(model.obs) if table is None else table

    def one(p: Array) -> EFETerms:
        return policy_efe(model, belief, p, weights, discount=discount, lam=lam, table=table)

    return jax.vmap(one)(jnp.asarray(policies, dtype=jnp.int32))


def enumerated_efe(
    model: Model,
    belief: Array,
    depth: int,
    weights: Array,
    *,
    discount: float,
    lam: float,
    how: Contraction = "dot",
    first: tuple[EFETerms, Array] | None = None,
    table: MITable | None = None,
) -> EFETerms:
    """EFE terms of all A^K policies, in ``enumerate_policies(A, K)`` order, (A^K,) leaves.

    Equal to ``exhaustive_efe`` on the full enumeration, computed by expanding the policy tree one
    level at a time so that shared prefixes are scored once (sum_t A^t one-step evaluations
    instead of K A^K). ``first`` may pass ``one_step_efe(model, belief, weights, lam, how)``
    when the caller already has it (it is then not recomputed); ``table`` as ``one_step_efe``.
    """
    if int(depth) < 1:
        raise ValueError(f"depth must be >= 1, got {depth}")
    table = mi_tables(model.obs) if table is None else table
    n_act = model.transitions.shape[1]
    beliefs = belief[None]  # (A^t, F, S)
    acc = None
    for t in range(int(depth)):
        if t == 0 and first is not None:
            comps, q = jax.tree.map(lambda x: x[None], first)
        else:
            comps, q = jax.vmap(lambda b: one_step_efe(model, b, weights, lam, how, table=table))(
                beliefs
            )
        disc = float(discount) ** t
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
        nb = predict(model, b, a)
        return nb, nb

    _, traj = jax.lax.scan(body, belief, policy)
    return traj
