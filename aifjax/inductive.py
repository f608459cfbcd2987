"""Inductive inference on categorical POMDPs: backward reachability of goal states in G.

I_f (depth, S_f) marks, per state factor f, which states can reach the goal set H_f (a 0/1
vector) within i steps: I_f[0] = H_f and I_f[i] = 1[R I_f[i-1] > 0], with R[s, s'] = 1 when some
action moves s to s' with probability above ``threshold``. The inductive value of a step is
    sum_f 1[any I_f[:, j]] (1 - I_f[m]) . q_next_f * log(epsilon),
j the most likely current state, m = max(first i with I_f[i, j] = 1, minus 1, 0): a belief that
leaves the states from which the goal stays reachable in time costs log(epsilon) per unit of
probability (Friston et al. 2023, "Active inference and intentional behaviour"). As pymdp 1.0
(``control.generate_I_matrix``, ``calc_inductive_value_t``): it is added to the negative EFE of
every policy step, anchored at the beliefs the policy starts from.

Shapes: F factors, S_f states, P policies, K depth of a policy, D inductive depth.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from aifjax import mdp
from aifjax.types import Array

_TINY = float(np.finfo(np.float64).eps)  # pymdp clips logs here


def reachability(
    st: mdp.Structure,
    model: mdp.DiscreteModel,
    goals: Sequence[Array],
    threshold: float = 0.1,
    depth: int = 1,
) -> tuple[Array, ...]:
    """I_f (depth, S_f) per factor from goal indicators H_f (S_f,) (pymdp's generate_I_matrix).

    Raises:
      ValueError: a factor whose transition depends on other factors, a goal of the wrong shape,
        or depth < 1.
    """
    if int(depth) < 1:
        raise ValueError(f"depth must be >= 1, got {depth}")
    if len(goals) != len(st.num_states):
        raise ValueError(f"goals must hold {len(st.num_states)} vectors, got {len(goals)}")
    out = []
    for f, (h, b) in enumerate(zip(goals, model.transitions, strict=True)):
        if st.b_deps[f] != (f,):
            raise ValueError(
                f"transitions[{f}] depends on factors {st.b_deps[f]}: reachability needs a "
                "factor whose transition depends on itself only"
            )
        if np.shape(h) != (st.num_states[f],):
            raise ValueError(f"goals[{f}] must have shape ({st.num_states[f]},), got {np.shape(h)}")
        n_u = len(st.b_controls[f])
        # R[s, s']: some action takes s to s' above the threshold (b is (U..., from, to))
        reach = jnp.any(b > threshold, axis=tuple(range(n_u))).astype(b.dtype)
        rows = [jnp.asarray(h, b.dtype)]
        for _ in range(int(depth) - 1):
            rows.append((reach @ rows[-1] > 0).astype(b.dtype))
        out.append(jnp.stack(rows))
    return tuple(out)


def inductive_value(
    qs: Sequence[Array], qs_next: Sequence[Array], reach: Sequence[Array], epsilon: float = 1e-3
) -> Array:
    """Inductive value () of predicted beliefs qs_next from beliefs qs (pymdp's
    calc_inductive_value_t); see the module doc."""
    log_eps = jnp.log(jnp.clip(jnp.asarray(epsilon, qs_next[0].dtype), _TINY))
    total = jnp.zeros((), qs_next[0].dtype)
    for q, q_next, i_f in zip(qs, qs_next, reach, strict=True):
        j = jnp.argmax(q)
        m = jnp.maximum(jnp.argmax(i_f[:, j]) - 1, 0)
        available = jnp.clip(jnp.sum(i_f[:, j]), 0, 1)
        total = total + available * jnp.dot((1.0 - i_f[m]) * log_eps, q_next)
    return total


def policy_inductive_value(
    st: mdp.Structure,
    model: mdp.DiscreteModel,
    qs: Sequence[Array],
    policy: Array,
    reach: Sequence[Array],
    epsilon: float = 1e-3,
) -> Array:
    """Inductive value () of one policy (K, C) summed over its steps, anchored at qs."""
    q, total = tuple(jnp.asarray(x) for x in qs), 0.0
    for a in policy:
        q = mdp.predict(st, model, q, a)
        total = total + inductive_value(qs, q, reach, epsilon)
    return total


def all_policies_inductive_value(
    st: mdp.Structure,
    model: mdp.DiscreteModel,
    qs: Sequence[Array],
    policies: Array,
    reach: Sequence[Array],
    epsilon: float = 1e-3,
) -> Array:
    """``policy_inductive_value`` of every policy (P, K, C): (P,). Subtract it from G
    (``mdp.all_policies_efe``'s ``g``) to plan as pymdp's ``use_inductive``.

    The policies are indexed statically (a Python loop over P): XLA on CPU (jaxlib 0.10.2)
    miscompiles a vmapped gather of B[u] with a traced u in large batches.
    """
    pols = np.asarray(policies)
    if pols.ndim != 3 or pols.shape[2] != len(st.num_controls):
        raise ValueError(
            f"policies must have shape (P, K, C = {len(st.num_controls)}), got {pols.shape}"
        )
    return jnp.stack([policy_inductive_value(st, model, qs, p, reach, epsilon) for p in pols])
