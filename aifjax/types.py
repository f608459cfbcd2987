"""Pytrees of the generic core.

Shapes (letters used throughout the package): F factors, S states per factor, O observation
dimensions (Gaussian) or outcomes (categorical), A joint actions, P policies, K policy depth,
H rollout horizon.

Conventions:
- Beliefs are probability arrays, (S,) for one factor and (F, S) for a model; filtering happens in
  log space internally (see ``aifjax.filtering``).
- Transitions are row-stochastic with row i = from state i (row-vector convention, b' = b @ B).
  A joint action a selects one matrix per factor: ``Model.transitions`` has shape (F, A, S, S), so
  action a moves factor f with ``transitions[f, a]``.
- Observation models of a ``Model`` carry a leading F axis on every leaf (the factors are
  stacked, and per-factor maths is ``vmap``-ed over that axis).
- Leaves are parameters only: what is derived from them (Cholesky factors, log-determinants,
  information-gain tables) is computed from them where it is used, so a model edited with
  ``_replace`` or ``jax.tree.map`` stays consistent and ``jax.grad`` through it is right.
"""

from __future__ import annotations

from typing import NamedTuple

import jax

Array = jax.Array


class GaussianObs(NamedTuple):
    """o | s = j ~ N(means[j], covs[j]); build with ``aifjax.gaussian_obs`` (validates, factors)."""

    means: Array  # (S, O)
    covs: Array  # (S, O, O) symmetric positive definite


class CategoricalObs(NamedTuple):
    """p(o | s = j) = matrix[o, j]; build with ``aifjax.categorical_obs`` (validates)."""

    matrix: Array  # (O, S) column-stochastic


ObsModel = GaussianObs | CategoricalObs


class GaussianMITable(NamedTuple):
    """Pairwise divergences D(p_i || p_j) between the state-conditional Gaussians.

    Derived from a model's covariances (``aifjax.epistemic.mi_tables``); a planner computes them
    once per call, so the mixture information gain of any belief costs one (S, S) log-sum-exp
    (Kolchinsky and Tracey 2017; see ``aifjax.epistemic``).
    """

    divergence: Array  # (S, S) D[i, j], zero diagonal
    kernel: Array  # (S, S) exp(-D[i, j]), precomputed so each estimate is one matmul


class CategoricalMITable(NamedTuple):
    """Entropy of each likelihood column, H[p(o | s = j)], for the exact information gain."""

    column_entropy: Array  # (S,)


MITable = GaussianMITable | CategoricalMITable


class Model(NamedTuple):
    """A factorised discrete-state generative model (F independent factors of S states).

    Build with ``aifjax.make_model`` (validates). Leaves are what one may vmap over; a model shared
    by a batch of simulations is passed with ``in_axes=None``.
    """

    obs: ObsModel  # every leaf with a leading (F,) axis
    transitions: Array  # (F, A, S, S) row-stochastic, row = from state
    log_preference: Array  # (F, S) log P(s) per state (E_{o|s}[log p~(o)], aifjax.preference)
    initial: Array  # (F, S) initial belief


class EFETerms(NamedTuple):
    """Expected-free-energy terms of an action or a policy (pymdp's names); every planner returns
    them. G = -(utility + lam info_gain + novelty): lam is 1 in ``aifjax.mdp``, a weight in
    ``aifjax.efe``'s one-step scoring.
    """

    utility: Array  # pragmatic value: expected log preference, higher is better
    info_gain: Array  # epistemic value: expected information gain about states, higher is better
    g: Array  # expected free energy, lower is better
    novelty: Array | None = None  # information gain about learned parameters; None: not scored
