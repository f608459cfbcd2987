"""Sophisticated inference on categorical POMDPs: recursive EFE over beliefs and outcomes.

The planning tree alternates observation nodes (beliefs q(s)) and policy nodes (one joint
action u). Expanding an observation node scores every action by its one-step negative EFE
n(q, u) = utility + state information gain, predicts q_u = B[u] q, and branches over the joint
outcomes o (top-k per modality, probabilities renormalised) whose predicted probability
p(o | q_u) exceeds ``observation_prune_threshold``; each outcome's child is the posterior
q(s | o) from the prior q_u. Backwards, a policy node is worth
    v(q, u) = n(q, u) + sum_o p(o | q_u) V(q(s | o)),
an observation node V(q) = sum_u pi(u) v(q, u) with pi = softmax(gamma v), and leaves V = 0
(Friston et al. 2021, "Sophisticated inference", Neural Computation 33(3)).

Pruning and stopping follow pymdp 1.0's ``pymdp.planning.si.si_policy_search`` exactly: the tree
grows one horizon per pass and is re-evaluated backwards after each pass; an action is not
expanded when its one-step softmax(gamma n) is <= ``policy_prune_threshold``, and is cut (with
its subtree) when its recursive pi(u) drops below it; a missing or cut action, or one without
outcome children, is worth -``prune_penalty``; the softmax runs over ``max_branching`` slots
(the empty ones worth -``prune_penalty``), an action keeps at most ``max_branching`` outcomes (in
top-k order), and growth stops once the root's pi has entropy <= ``entropy_stop_threshold`` (or
is still all zeros) or its V reaches ``neg_efe_stop_threshold``.

The tree is dense with static shapes: level l holds (P K)^l observation nodes (P actions, K =
min(max_branching, outcome combinations)), masked by liveness, so the search jits and vmaps with
no data-dependent control flow; pruning changes the result, not the work, and memory grows as
(P K)^(horizon - 1) (pymdp's node budget ``max_nodes`` has no counterpart: nothing runs out).
pymdp's node reuse by KL (``kl_threshold``) is not implemented (its default -1 disables it).
Gaussian outcome modalities have no finite outcome set to branch over: they are rejected.

Shapes: F factors, M modalities, P joint actions, N nodes of a level, K outcomes per action.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import xlogy

from aifjax import mdp
from aifjax.types import Array, GaussianObs

_EPS = float(np.finfo(np.float64).eps)


@dataclass(frozen=True)
class SIConfig:
    """Search settings (static), named and defaulted as pymdp's ``si_policy_search``."""

    horizon: int = 5
    max_branching: int = 10
    policy_prune_threshold: float = 1 / 16
    observation_prune_threshold: float = 1 / 16
    entropy_stop_threshold: float = 0.5
    neg_efe_stop_threshold: float = 1e10
    prune_penalty: float = 512.0
    gamma: float = 1.0
    topk_obs: int = 10000
    num_iter: int = 16  # FPI sweeps of each outcome's posterior

    def __post_init__(self) -> None:
        if int(self.horizon) < 1 or int(self.max_branching) < 1 or int(self.topk_obs) < 1:
            raise ValueError(
                f"horizon, max_branching and topk_obs must be >= 1, got {self.horizon}, "
                f"{self.max_branching}, {self.topk_obs}"
            )


class SIResult(NamedTuple):
    """The root of the search. values: recursive negative EFE v(q, u) per joint action."""

    q_pi: Array  # (P,) pi(u) at the root (pymdp's q_pi)
    values: Array  # (P,) v(q, u); -prune_penalty where cut
    value: Array  # () V(q) = sum_u pi(u) v(q, u)
    depth: Array  # () int32 horizons expanded before the search stopped


class _Expansion(NamedTuple):
    neg_efe: Array  # (N, P) one-step n(q, u)
    slot_live: Array  # (N, P) expanded and not cut
    keep: Array  # (N, P, K) kept outcome children
    prob: Array  # (N, P, K) their p(o | q_u)
    child_qs: tuple[Array, ...] | None  # (N P K, S_f) posteriors; None at the last level


def _combinations(ks: list[int]) -> np.ndarray:
    """Top-k coordinates (prod ks, M) of every outcome combination, the last modality fastest."""
    grids = np.meshgrid(*[np.arange(k) for k in ks], indexing="ij")
    return np.stack([g.reshape(-1) for g in grids], axis=1)


def _check(st: mdp.Structure, model: mdp.DiscreteModel, config: SIConfig) -> int:
    for m, a in enumerate(model.likelihoods):
        if isinstance(a, GaussianObs):
            raise ValueError(
                f"likelihoods[{m}] is Gaussian: sophisticated inference branches over a finite "
                "outcome set, so only categorical modalities are supported"
            )
    p = int(np.prod(st.num_controls))
    if p > config.max_branching:
        raise ValueError(
            f"max_branching ({config.max_branching}) must be >= the number of joint actions ({p})"
        )
    return p


def sophisticated_search(
    st: mdp.Structure,
    model: mdp.DiscreteModel,
    qs: tuple[Array, ...],
    config: SIConfig = SIConfig(),
) -> SIResult:
    """Sophisticated-inference tree search from beliefs qs (S_f,); see the module doc.

    Actions are ``mdp.enumerate_policies(st.num_controls, 1)`` in that order. Pure: jit it with
    ``st`` and ``config`` static (closed over) and vmap it over a batch of beliefs or models.
    """
    num_p = _check(st, model, config)
    policies = mdp.enumerate_policies(st.num_controls, 1)[:, 0]  # (P, C) numpy: static
    ks = [min(config.topk_obs, o) for o in st.num_obs]
    coords = _combinations(ks)  # (Ncomb, M)
    k_out = min(config.max_branching, coords.shape[0])
    gamma, pen = config.gamma, config.prune_penalty
    dtype = jnp.result_type(*[q.dtype for q in qs])

    def one_action(q, u):
        nxt, util, info, _ = mdp.step_terms(st, model, q, u)
        qo = mdp.expected_obs(st, model, nxt)
        tops = [jax.lax.top_k(o, k) for o, k in zip(qo, ks, strict=True)]
        obs = jnp.stack([idx[coords[:, m]] for m, (_, idx) in enumerate(tops)], axis=1)
        prob = jnp.ones(coords.shape[0], dtype)
        for m, (val, _) in enumerate(tops):
            prob = prob * (val / jnp.sum(val))[coords[:, m]]
        return nxt, util + info, obs, prob

    def all_actions(q):
        # actions as static indices: XLA on CPU (jaxlib 0.10.2) miscompiles a vmapped gather of
        # B[u] with a traced u once the batch reaches a few hundred rows
        outs = [one_action(q, u) for u in policies]
        return jax.tree.map(lambda *xs: jnp.stack(xs), *outs)

    def expand(level_qs, live, last):
        nxt, neg, obs, prob = jax.vmap(all_actions)(level_qs)
        pi = jax.nn.softmax(gamma * neg, axis=-1)
        slot_live = live[:, None] & (pi > config.policy_prune_threshold)
        valid = slot_live[..., None] & (prob > config.observation_prune_threshold)
        # the first K valid combinations in top-k order (pymdp keeps max_branching of them)
        order = jnp.argsort(~valid, axis=-1, stable=True)[..., :k_out]
        keep = jnp.take_along_axis(valid, order, -1)
        prob_k = jnp.take_along_axis(prob, order, -1)
        child_qs = None
        if not last:
            idx = jnp.broadcast_to(order[..., None], order.shape + obs.shape[-1:])
            obs_k = jnp.take_along_axis(obs, idx, -2)  # (N, P, K, M)
            prior = tuple(jnp.repeat(x.reshape(-1, x.shape[-1]), k_out, axis=0) for x in nxt)
            child_qs = jax.vmap(lambda p, o: mdp.infer_states(st, model, p, o, config.num_iter))(
                prior, obs_k.reshape(-1, obs_k.shape[-1])
            )
        return _Expansion(neg, slot_live, keep, prob_k, child_qs)

    def backward(levels, h):
        """Re-evaluate levels h..0 (leaves below h are worth 0); cut what falls below."""
        value_below = None
        out = list(levels)
        for lvl in range(h, -1, -1):
            e = out[lvl]
            keep = e.keep & e.slot_live[..., None]
            below = 0.0
            if value_below is not None:
                below = jnp.sum(e.prob * keep * value_below.reshape(keep.shape), axis=-1)
            v = jnp.where(e.slot_live & jnp.any(keep, -1), e.neg_efe + below, -pen)
            slots = jnp.concatenate(
                [v, jnp.full((v.shape[0], config.max_branching - num_p), -pen, v.dtype)], -1
            )
            pi = jax.nn.softmax(gamma * slots, axis=-1)
            value_below = jnp.sum(pi * slots, axis=-1)
            out[lvl] = e._replace(
                slot_live=e.slot_live & (pi[:, :num_p] >= config.policy_prune_threshold)
            )
            if lvl == 0:
                root = (pi, v, value_below[0])
        return out, root

    level_qs = tuple(jnp.asarray(q, dtype)[None] for q in qs)
    live = jnp.ones((1,), bool)
    levels: list[_Expansion] = []
    q_root = jnp.zeros(config.max_branching, dtype)
    values = jnp.full(num_p, -pen, dtype)
    value = jnp.zeros((), dtype)
    active = jnp.asarray(True)
    depth = jnp.zeros((), jnp.int32)
    for h in range(config.horizon):
        levels.append(expand(level_qs, live, h == config.horizon - 1))
        levels, (pi, v, val) = backward(levels, h)
        q_root = jnp.where(active, pi, q_root)
        values = jnp.where(active, v[0], values)
        value = jnp.where(active, val, value)
        depth = depth + active.astype(jnp.int32)
        entropy = -jnp.sum(xlogy(q_root, jnp.clip(q_root, _EPS)))
        active = (
            active
            & (jnp.all(q_root == 0) | (entropy > config.entropy_stop_threshold))
            & (value < config.neg_efe_stop_threshold)
        )
        # what was cut takes its subtree with it: the next level's live nodes
        live = jnp.ones((1,), bool)
        for e in levels:
            live = (live[:, None, None] & e.slot_live[..., None] & e.keep).reshape(-1)
        if levels[-1].child_qs is not None:
            level_qs = levels[-1].child_qs
    return SIResult(q_root[0, :num_p], values, value, depth)
