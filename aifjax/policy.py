"""Policy posterior and action selection.

q(pi) = softmax(-gamma G(pi) + log E(pi)) with a policy precision gamma and a habit (prior over
policies) E; the marginal of q(pi) over the first action of each control factor,
p(u_c) = sum_pi q(pi) [pi_0c = u_c]; and the choice of an action, pymdp's vocabulary:
sampling mode "marginal" (from each p(u_c), ``control.sample_action``) or "full" (a policy from
q(pi), then its first action, ``control.sample_policy``); selection "deterministic" (the argmax,
ties to the lowest index) or "stochastic" (a draw from softmax(alpha log p) at an action
precision alpha, 16 by default as pymdp). The policies themselves: ``enumerate_policies``.

Shapes: P policies, K policy depth, C control factors, U actions of a control factor.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from aifjax.reductions import small_softmax, small_sum
from aifjax.types import Array

Selection = Literal["deterministic", "stochastic"]
SamplingMode = Literal["marginal", "full"]

# Clip floor of log p(u) in stochastic selection: pymdp's log_stable (float64 machine epsilon).
_TINY = float(np.finfo(np.float64).eps)


def enumerate_policies(num_controls: int | Sequence[int], depth: int) -> np.ndarray:
    """Every action sequence of depth K: (U^K, K) int32 for one control factor of U actions
    (an int), (P, K, C) int32 for a sequence of C control factors; lexicographic, the last
    control factor of the last step fastest (pymdp's ``construct_policies`` order)."""
    sizes = [num_controls] if isinstance(num_controls, int) else list(num_controls)
    if int(depth) < 1 or not sizes or min(sizes) < 1:
        raise ValueError(f"depth and every num_controls must be >= 1, got {depth}, {num_controls}")
    rows = list(itertools.product(*[range(u) for u in sizes * int(depth)]))
    pols = np.asarray(rows, np.int32).reshape(len(rows), int(depth), len(sizes))
    return pols[:, :, 0] if isinstance(num_controls, int) else pols


def policy_posterior(
    g: Array, gamma: float | Array = 16.0, log_habit: Array | None = None
) -> Array:
    """q(pi) = softmax(-gamma G + log E), (P,).

    Args:
      g: (P,) expected free energy of each policy (lower is better).
      gamma: policy precision (a float or a () array, e.g. a vmapped parameter).
      log_habit: (P,) log E, the log prior over policies; None for a flat habit.
    """
    if np.ndim(g) != 1:
        raise ValueError(f"g must have shape (P,), got shape {np.shape(g)}")
    logits = -jnp.asarray(gamma, dtype=g.dtype) * g
    if log_habit is not None:
        if np.shape(log_habit) != np.shape(g):
            raise ValueError(
                f"log_habit must have shape (P,) = {np.shape(g)}, got shape {np.shape(log_habit)}"
            )
        logits = logits + log_habit
    return small_softmax(logits)


def _as_factored(policies: Array) -> Array:
    pols = jnp.asarray(policies, dtype=jnp.int32)
    if pols.ndim == 2:  # (P, K) joint actions: one control factor
        pols = pols[:, :, None]
    if pols.ndim != 3:
        raise ValueError(f"policies must have shape (P, K) or (P, K, C), got shape {pols.shape}")
    return pols


def action_marginals(
    q_pi: Array, policies: Array, num_controls: int | Sequence[int]
) -> tuple[Array, ...]:
    """First-action marginals of q(pi), one (U_c,) array per control factor.

    Args:
      q_pi: (P,) policy posterior.
      policies: (P, K) joint-action sequences or (P, K, C) one action per control factor.
      num_controls: U_c of each control factor (an int for (P, K) policies).
    """
    pols = _as_factored(policies)
    sizes = (num_controls,) if isinstance(num_controls, int) else tuple(num_controls)
    if len(sizes) != pols.shape[2] or pols.shape[0] != np.shape(q_pi)[0]:
        raise ValueError(
            f"policies (shape {pols.shape}) must have P = {np.shape(q_pi)[0]} rows and one "
            f"column per control factor of num_controls = {sizes}"
        )
    out = []
    for c, u in enumerate(sizes):
        onehot = pols[:, 0, c][:, None] == jnp.arange(u, dtype=jnp.int32)[None, :]  # (P, U)
        out.append(small_sum(jnp.where(onehot, q_pi[:, None], 0.0), 0))
    return tuple(out)


def select_action(
    key: Array, marginal: Array, selection: Selection = "deterministic", alpha: float = 16.0
) -> Array:
    """One action () int32 of a control factor from its marginal (U,).

    "deterministic": argmax (ties to the lowest index); "stochastic": a draw from
    softmax(alpha log marginal), the log clipped at machine epsilon as pymdp does.
    """
    if selection == "deterministic":
        return jnp.argmax(marginal).astype(jnp.int32)
    if selection != "stochastic":
        raise ValueError(f"selection must be 'deterministic' or 'stochastic', got {selection!r}")
    logits = alpha * jnp.log(jnp.clip(marginal, _TINY))
    return jax.random.categorical(key, logits).astype(jnp.int32)


def select_actions(
    key: Array,
    q_pi: Array,
    policies: Array,
    num_controls: int | Sequence[int],
    selection: Selection = "deterministic",
    alpha: float = 16.0,
) -> tuple[Array, tuple[Array, ...]]:
    """Actions (C,) int32, one per control factor, and the marginals they were chosen from.

    Each control factor draws with its own subkey (split from ``key``).
    """
    marginals = action_marginals(q_pi, policies, num_controls)
    keys = jax.random.split(key, len(marginals))
    acts = [select_action(k, m, selection, alpha) for k, m in zip(keys, marginals, strict=True)]
    return jnp.stack(acts), marginals


def choose_actions(
    key: Array,
    q_pi: Array,
    policies: Array,
    num_controls: int | Sequence[int],
    selection: Selection = "deterministic",
    alpha: float = 16.0,
    sampling_mode: SamplingMode = "marginal",
) -> tuple[Array, tuple[Array, ...]]:
    """Actions (C,) int32 in either sampling mode, and the first-action marginals.

    "marginal": ``select_actions``. "full": one policy from q(pi) (argmax, or a draw from
    softmax(alpha log q(pi)), the log clipped at machine epsilon), then its first actions.
    """
    if sampling_mode == "marginal":
        return select_actions(key, q_pi, policies, num_controls, selection, alpha)
    if sampling_mode != "full":
        raise ValueError(f"sampling_mode must be 'marginal' or 'full', got {sampling_mode!r}")
    marginals = action_marginals(q_pi, policies, num_controls)
    idx = select_action(key, q_pi, selection, alpha)
    return _as_factored(policies)[idx, 0], marginals
