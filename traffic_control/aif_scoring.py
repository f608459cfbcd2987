"""The AIF controllers' scoring, built on the core's hooks (``aifjax.efe.one_step_efe``, a
``ScoreFn`` and a ``ChoiceFn`` of ``aifjax.rollout``).

- ``load_shares``: SPEC 6.3's pragmatic weights w~_d = w_d / sum_d w_d of a nonnegative load w
  (equal shares at zero load).
- ``one_step_terms``: the core's one-step PV, EV, G with, as an option, the published code's
  per-decision renormalisation (SPEC 6.3, last item: PV and EV each divided by |its sum over the
  actions|; a zero sum is left alone), G = -(PV + lambda EV) of the rescaled terms.
- ``load_score_fn``: the rollout's ScoreFn with the weights from a load carried along it: the
  observed counts at the first step, the expected counts under the predicted belief after
  (SPEC 6.3, PV).
- ``lagged_choice``: the published continuation (SPEC 6.2 step 4): the action applied at step
  t + 1 is the argmin of step t's scores; ``continuation(lagged)`` picks it or the core's
  ``argmin_choice`` (the argmin at the current belief).

Shapes: F factors (directions or phases), S states, A actions.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from aifjax.efe import Contraction, one_step_efe
from aifjax.rollout import ChoiceFn, OneStep, ScoreFn, argmin_choice
from aifjax.types import EFETerms, MITable, Model

Array = jax.Array


def load_shares(loads: Array) -> Array:
    """(F,) each factor's share loads / sum(loads) of a nonnegative load; equal shares at 0."""
    total = jnp.sum(loads)
    safe = jnp.where(total > 0, total, 1.0)
    return jnp.where(total > 0, loads / safe, jnp.full_like(loads, 1.0 / loads.shape[0]))


def _nonzero(x: Array) -> Array:
    return jnp.where(x > 0, x, 1.0)


def one_step_terms(
    model: Model,
    belief: Array,
    weights: Array,
    lam: float | Array,
    how: Contraction = "dot",
    rescale: bool = False,
    *,
    table: MITable | None = None,
) -> tuple[EFETerms, Array]:
    """``aifjax.efe.one_step_efe``; with ``rescale`` PV and EV are each divided by |its sum over
    the A actions| (a zero sum is left alone) and G = -(PV + lam EV) of the rescaled terms.
    ``table``: the information-gain tables (``aifjax.epistemic.mi_tables``), as the core's.
    Returns (EFETerms with (A,) leaves, predicted beliefs (A, F, S))."""
    comps, q = one_step_efe(model, belief, weights, lam, how, table=table)
    if not rescale:
        return comps, q
    pv = comps.utility / _nonzero(jnp.abs(jnp.sum(comps.utility)))
    ev = comps.info_gain / _nonzero(jnp.abs(jnp.sum(comps.info_gain)))
    return EFETerms(utility=pv, info_gain=ev, g=-(pv + lam * ev)), q


def load_score_fn(lam: float | Array, how: Contraction = "dot", rescale: bool = False) -> ScoreFn:
    """The rollout's ScoreFn with pragmatic weights from a load carried along it.

    params = (model, state_load (S,), table): the load of each state (its mean vehicle count)
    and the information-gain tables (``aifjax.epistemic.mi_tables``, or None);
    belief (F, S); aux = loads (F,), the current load of each factor (the observed counts).
    PV weights = ``load_shares(aux)``; the next aux is the expected load q_af . state_load of each
    predicted factor belief. ``rescale`` as in ``one_step_terms``.
    """

    def score(params: tuple[Model, Array, MITable | None], belief: Array, loads: Array) -> OneStep:
        model, state_load, table = params
        comps, q = one_step_terms(model, belief, load_shares(loads), lam, how, rescale, table=table)
        return OneStep(g=comps.g, components=comps, next_belief=q, next_aux=q @ state_load)

    return score


def lagged_choice(scores: Array, memory: Array) -> tuple[Array, Array]:
    """SPEC 6.2 step 4 as a ``ChoiceFn``: apply the greedy choice of the previous step (carried
    as the memory) and remember this step's argmin (ties to the lowest index, NS)."""
    return memory, jnp.argmin(scores).astype(jnp.int32)


def continuation(lagged: bool) -> ChoiceFn:
    """The greedy continuation's rule: ``lagged_choice`` (the published code's) or the core's
    ``argmin_choice`` (the argmin at the current belief)."""
    return lagged_choice if lagged else argmin_choice
