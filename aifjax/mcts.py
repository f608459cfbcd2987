"""Monte Carlo tree search over a categorical POMDP's beliefs with mctx (optional extra ``mcts``).

The model is its own simulator, as pymdp 1.0's ``pymdp.planning.mcts.mcts_policy_search``: a
node's embedding is the belief q(s); taking joint action u earns the reward n(q, u) = utility +
state information gain (the one-step negative EFE), one outcome per modality is drawn from the
predicted q(o_m) (keys split per modality, in order), the discount is the probability of the
drawn outcomes (prod_m q(o_m)), and the child is the posterior q(s | o) from the prior B[u] q.
Prior logits are the log habit log E (flat by default) and leaf values 0; the search is mctx's
Gumbel MuZero (or MuZero) policy. Given the same key and settings it draws what pymdp draws.

Outcomes must be categorical (a Gaussian modality has no probability mass for the discount).

Shapes: F factors, P joint actions (``mdp.enumerate_policies(num_controls, 1)``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from aifjax import mdp
from aifjax.types import Array, GaussianObs


def _mctx():
    try:
        import mctx
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError(
            "aifjax.mcts needs mctx: install aifjax with the 'mcts' extra "
            "(pip install 'aifjax[mcts]')"
        ) from err
    return mctx


@dataclass(frozen=True)
class MCTSConfig:
    """Search settings (static). algorithm: 'gumbel' (mctx.gumbel_muzero_policy, pymdp's
    default) or 'muzero' (mctx.muzero_policy)."""

    num_simulations: int = 64
    max_depth: int = 6
    algorithm: str = "gumbel"
    num_iter: int = 16  # FPI sweeps of each posterior

    def __post_init__(self) -> None:
        if self.algorithm not in ("gumbel", "muzero"):
            raise ValueError(f"algorithm must be 'gumbel' or 'muzero', got {self.algorithm!r}")
        if int(self.num_simulations) < 1 or int(self.max_depth) < 1:
            raise ValueError(
                f"num_simulations and max_depth must be >= 1, got {self.num_simulations}, "
                f"{self.max_depth}"
            )


class MCTSResult(NamedTuple):
    q_pi: Array  # (P,) the search's action weights (pymdp's q_pi)
    action: Array  # () int32 the joint action the policy picked (index into P)
    visit_counts: Array  # (P,) root visits
    qvalues: Array  # (P,) root Q values
    value: Array  # () root value


def mcts_search(
    key: Array,
    st: mdp.Structure,
    model: mdp.DiscreteModel,
    qs: Sequence[Array],
    config: MCTSConfig = MCTSConfig(),
    log_habit: Array | None = None,
) -> MCTSResult:
    """Search from beliefs qs (S_f,) for one agent (vmap over agents; each its own key)."""
    mctx = _mctx()
    for m, a in enumerate(model.likelihoods):
        if isinstance(a, GaussianObs):
            raise ValueError(f"likelihoods[{m}] is Gaussian: MCTS draws categorical outcomes only")
    policies = mdp.enumerate_policies(st.num_controls, 1)[:, 0]  # (P, C) numpy: static
    num_p = policies.shape[0]
    dtype = jnp.result_type(*[jnp.asarray(q).dtype for q in qs])
    habit = jnp.zeros(num_p, dtype) if log_habit is None else jnp.asarray(log_habit, dtype)
    if habit.shape != (num_p,):
        raise ValueError(f"log_habit must have shape ({num_p},), got {habit.shape}")
    flat = jnp.log(jnp.full(num_p, 1.0 / num_p, dtype)) if log_habit is None else habit

    def transition(q, action):
        # every action's prediction, then the chosen one by a one-hot sum (exact): XLA on CPU
        # (jaxlib 0.10.2) miscompiles a batched gather of B[u] with a traced u
        outs = [mdp.step_terms(st, model, q, u)[:3] for u in policies]
        nxt, util, info = jax.tree.map(lambda *xs: jnp.stack(xs), *outs)
        w = jax.nn.one_hot(action, num_p, dtype=dtype)
        nxt = tuple(w @ x for x in nxt)
        return nxt, w @ (util + info)

    def recurrent_fn(params, rng_key, action, embedding):
        del params
        nxt, reward = jax.vmap(transition)(embedding, action)  # batch of one
        qo = jax.vmap(lambda q: mdp.expected_obs(st, model, q))(nxt)
        discount = jnp.ones_like(reward)
        obs = []
        for o_m, n_m in zip(qo, st.num_obs, strict=True):
            rng_key, sub = jax.random.split(rng_key)
            draw = jax.random.categorical(sub, jnp.log(o_m))  # (1,)
            discount = discount * jnp.sum(jax.nn.one_hot(draw, n_m, dtype=dtype) * o_m, -1)
            obs.append(draw)
        obs = jnp.stack(obs, axis=-1)
        post = jax.vmap(lambda p, o: mdp.infer_states(st, model, p, o, config.num_iter))(nxt, obs)
        out = mctx.RecurrentFnOutput(
            reward=reward,
            discount=discount,
            prior_logits=jnp.broadcast_to(flat, (1, num_p)),
            value=jnp.zeros_like(reward),
        )
        return out, post

    root = mctx.RootFnOutput(
        prior_logits=flat[None],
        value=jnp.zeros((1,), dtype),
        embedding=tuple(jnp.asarray(q, dtype)[None] for q in qs),
    )
    search = mctx.gumbel_muzero_policy if config.algorithm == "gumbel" else mctx.muzero_policy
    out = search(
        None,
        key,
        root,
        recurrent_fn,
        num_simulations=config.num_simulations,
        max_depth=config.max_depth,
    )
    summary = out.search_tree.summary()
    return MCTSResult(
        q_pi=out.action_weights[0],
        action=out.action[0].astype(jnp.int32),
        visit_counts=summary.visit_counts[0],
        qvalues=summary.qvalues[0],
        value=summary.value[0],
    )
