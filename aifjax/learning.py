"""Learning of the generative model's parameters from the agent's own posteriors.

Categorical likelihoods and transitions carry Dirichlet concentrations; one step of learning is
the conjugate (variational) update with a learning rate eta and a forgetting factor omega:

  likelihood  p_A[o, s]     <- omega p_A[o, s]     + eta o_t[o] q_t(s)
  transitions p_B[a, i, j]  <- omega p_B[a, i, j]  + eta [a_{t-1} = a] q_{t-1}(i) q_t(j)

(row i = from state, as ``Model.transitions``; pymdp's update is omega = 1, with B transposed).
omega in (0, 1] discounts old counts (exponential forgetting: an effective memory of about
1 / (1 - omega) steps), so a learner can track a drifting world. The point estimate is the
Dirichlet mean (``dirichlet_mean``). Novelty, the expected information gain about the parameters
(Da Costa et al. 2020, Eq. D.15, the exact form pymdp 1.0 uses), is an optional EFE term.

Gaussian likelihoods learn by the Normal-Inverse-Wishart conjugate update with the state
posterior as soft assignment (``NIW``, ``learn_gaussian``), with the same forgetting.

Preferences C, initial states D and habits E are Dirichlet counts too (Friston et al. 2016,
"Active inference and learning"; SPM's spm_MDP_VB_X), each one vector:

  preferences p_C[o] <- omega p_C[o] + eta o_t[o]        (the outcomes met; log C = log mean)
  initial     p_D[s] <- omega p_D[s] + eta q_1(s)        (the posterior at the first step)
  habits      p_E[pi] <- omega p_E[pi] + eta q(pi)       (the policy posterior; log E = log mean)

Entries with zero concentration are structural zeros and stay zero (SPM; pymdp's legacy
``update_state_prior_dirichlet``). These rules do not depend on the observation model, so they
serve the factorised Gaussian models as they do the categorical ones (a (F, S) p_D learns every
factor's initial belief at once). A preference over Gaussian outcomes is not a Dirichlet: its
analogue is ``learn_gaussian`` of a one-state ``NIW`` (posterior ``[1.0]``) on the outcomes met.

Every function is pure, written for one example (vmap over a batch, ``lax.scan`` over time).
Shapes: S states, O outcomes (categorical) or dimensions (Gaussian), A actions, F factors.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import digamma

from aifjax.observation import gaussian_obs
from aifjax.reductions import small_sum
from aifjax.types import Array, GaussianObs

# pymdp clips Dirichlet parameters at float64 machine epsilon before dividing or taking logs.
_TINY = float(np.finfo(np.float64).eps)


def dirichlet_mean(p: Array, axis: int = 0) -> Array:
    """Expected categorical probabilities of Dirichlet concentrations p, over ``axis``."""
    p = jnp.clip(p, _TINY)
    return p / small_sum(p, axis, keepdims=True)


def _check_rates(lr: float | Array, forget: float | Array) -> None:
    for name, x in (("lr", lr), ("forget", forget)):
        if np.ndim(x) != 0:
            raise ValueError(f"{name} must be a scalar, got shape {np.shape(x)}")
    if not isinstance(forget, jax.core.Tracer) and not 0.0 < float(forget) <= 1.0:
        raise ValueError(f"forget must lie in (0, 1], got {float(forget)}")


def learn_likelihood(
    p_a: Array,
    outcome: Array,
    posterior: Array,
    *,
    lr: float | Array = 1.0,
    forget: float | Array = 1.0,
) -> Array:
    """Dirichlet update of one categorical likelihood, p_A (O, S) <- omega p_A + eta o q(s)^T.

    Args:
      p_a: (O, S) concentrations, column j the Dirichlet of p(o | s = j).
      outcome: () int outcome index, or (O,) an outcome distribution.
      posterior: (S,) q(s) at the time of the outcome.
    """
    if np.ndim(p_a) != 2:
        raise ValueError(f"p_a must have shape (O, S), got shape {np.shape(p_a)}")
    n_out, n_s = np.shape(p_a)
    if np.shape(posterior) != (n_s,):
        raise ValueError(f"posterior must have shape (S,) = ({n_s},), got {np.shape(posterior)}")
    _check_rates(lr, forget)
    o = _as_distribution(outcome, n_out, p_a.dtype)
    return forget * p_a + lr * o[:, None] * posterior[None, :]


def _as_distribution(outcome: Array, n: int, dtype: jnp.dtype) -> Array:
    if np.ndim(outcome) == 0:
        return jax.nn.one_hot(outcome, n, dtype=dtype)
    if np.shape(outcome) != (n,):
        raise ValueError(
            f"outcome must be an index () or a distribution ({n},), got shape {np.shape(outcome)}"
        )
    return jnp.asarray(outcome, dtype)


def learn_transitions(
    p_b: Array,
    prev: Array,
    posterior: Array,
    action: Array,
    *,
    lr: float | Array = 1.0,
    forget: float | Array = 1.0,
) -> Array:
    """Dirichlet update of one factor's action-conditioned transitions (``transitions[f]``).

    p_B[a, i, j] <- omega p_B[a, i, j] + eta [action = a] prev[i] posterior[j]: the pair
    (q_{t-1}, q_t) of the agent's own posteriors around the action taken at t-1 (the
    mean-field joint pymdp uses). Forgetting applies to every action's counts.

    Args:
      p_b: (A, S, S) concentrations, row i = from state; ``dirichlet_mean(p_b, -1)`` is B.
      prev: (S,) posterior before the action. posterior: (S,) posterior after it.
      action: () int the action taken; an out-of-range action (e.g. -1, "none yet") adds nothing.
    """
    if np.ndim(p_b) != 3 or np.shape(p_b)[1] != np.shape(p_b)[2]:
        raise ValueError(f"p_b must have shape (A, S, S), got shape {np.shape(p_b)}")
    n_a, n_s, _ = np.shape(p_b)
    for name, x in (("prev", prev), ("posterior", posterior)):
        if np.shape(x) != (n_s,):
            raise ValueError(f"{name} must have shape (S,) = ({n_s},), got shape {np.shape(x)}")
    _check_rates(lr, forget)
    onehot = jax.nn.one_hot(action, n_a, dtype=p_b.dtype)  # all zeros when out of range
    return forget * p_b + lr * onehot[:, None, None] * jnp.outer(prev, posterior)[None]


def learn_model_transitions(
    p_b: Array,
    prev: Array,
    posterior: Array,
    action: Array,
    *,
    lr: float | Array = 1.0,
    forget: float | Array = 1.0,
) -> Array:
    """``learn_transitions`` for every factor of a ``Model``: p_b (F, A, S, S), beliefs (F, S).

    The joint action ``action`` () selects ``transitions[f, action]`` in every factor, as
    ``aifjax.filtering.predict`` does; ``dirichlet_mean(p_b, -1)`` is the new transitions.
    """
    if np.ndim(p_b) != 4:
        raise ValueError(f"p_b must have shape (F, A, S, S), got shape {np.shape(p_b)}")
    return jax.vmap(lambda p, q0, q1: learn_transitions(p, q0, q1, action, lr=lr, forget=forget))(
        p_b, prev, posterior
    )


def learn_transitions_sequence(
    p_b: Array,
    beliefs: Array,
    actions: Array,
    *,
    lr: float | Array = 1.0,
    forget: float | Array = 1.0,
) -> Array:
    """``learn_transitions`` along a window: beliefs (T, S), actions (T-1,) (a ``lax.scan``).

    With forget = 1 this is p_b + eta sum_t [a_t = a] q_t q_{t+1}^T, pymdp's batch update over a
    window of posteriors (filtered or smoothed, see ``aifjax.smoothing``).
    """
    if np.ndim(beliefs) != 2 or np.shape(actions) != (np.shape(beliefs)[0] - 1,):
        raise ValueError(
            f"beliefs (T, S) and actions (T-1,) disagree: shapes "
            f"{np.shape(beliefs)} and {np.shape(actions)}"
        )

    def body(p, xs):
        q0, q1, a = xs
        return learn_transitions(p, q0, q1, a, lr=lr, forget=forget), None

    p_b, _ = jax.lax.scan(body, p_b, (beliefs[:-1], beliefs[1:], actions))
    return p_b


def info_gain_weights(p: Array, axis: int) -> Array:
    """W = log a0 - log a + psi(a + 1) - psi(a0 + 1), a0 the sum over ``axis``; 0 where a = 0.

    The expected KL of one more count to the posterior Dirichlet (Da Costa et al. 2020 Eq. D.15
    written with the digamma recurrence; minus pymdp's ``spm_wnorm``), the novelty weights.
    """
    safe = jnp.clip(p, _TINY)
    total = jnp.clip(jnp.sum(safe, axis=axis, keepdims=True), _TINY)
    w = jnp.log(total) - jnp.log(safe) + digamma(safe + 1.0) - digamma(total + 1.0)
    return jnp.where(p > 0, w, 0.0)


def likelihood_novelty(p_a: Array, belief: Array) -> Array:
    """Expected information gain about p_A (O, S) from one outcome at predicted belief (S,), ().

    sum_o q(o) sum_s W[o, s] q(s) with q(o) = mean(p_A) q and W of Eq. D.15 (pymdp's
    ``calc_negative_pA_info_gain`` with the sign flipped). Higher is more to learn.
    """
    qo = dirichlet_mean(p_a, 0) @ belief
    return qo @ (info_gain_weights(p_a, 0) @ belief)


def transition_novelty(p_b_a: Array, prev: Array, predicted: Array) -> Array:
    """Expected information gain about the transitions p_B[a] (S, S) of the action taken, ().

    sum_j q'(j) sum_i W[i, j] q(i): q = belief before the action, q' = the prediction after
    it; W normalised over the to-state axis (row = from). pymdp's ``calc_negative_pB_info_gain``
    with the sign flipped and B transposed.
    """
    return predicted @ (prev @ info_gain_weights(p_b_a, 1))


class NIW(NamedTuple):
    """Normal-Inverse-Wishart posteriors of S state-conditional Gaussians N(mu_j, Sigma_j).

    mu_j | Sigma_j ~ N(mean_j, Sigma_j / kappa_j), Sigma_j ~ IW(scatter_j, dof_j).
    """

    kappa: Array  # (S,) pseudo-count of the mean
    mean: Array  # (S, O)
    dof: Array  # (S,) degrees of freedom nu, > O + 1 for a finite expected covariance
    scatter: Array  # (S, O, O) Psi


def niw_prior(means: Array, covs: Array, kappa: float = 1.0, dof: float | None = None) -> NIW:
    """An NIW prior centred on ``means`` (S, O) whose expected covariance is ``covs`` (S, O, O).

    dof defaults to O + 2 (the weakest prior with a finite mean covariance); scatter is then
    covs (dof - O - 1).
    """
    if np.ndim(means) != 2:
        raise ValueError(f"means must have shape (S, O), got shape {np.shape(means)}")
    s, o = np.shape(means)
    if np.shape(covs) != (s, o, o):
        raise ValueError(f"covs must have shape (S, O, O) = {(s, o, o)}, got {np.shape(covs)}")
    dof = float(o + 2) if dof is None else float(dof)
    if not dof > o + 1 or not kappa > 0:
        raise ValueError(f"dof must be > O + 1 = {o + 1} and kappa > 0, got {dof}, {kappa}")
    means = jnp.asarray(means)
    dt = means.dtype
    return NIW(
        kappa=jnp.full((s,), kappa, dt),
        mean=means,
        dof=jnp.full((s,), dof, dt),
        scatter=jnp.asarray(covs, dt) * (dof - o - 1),
    )


def learn_gaussian(
    niw: NIW,
    o: Array,
    posterior: Array,
    *,
    lr: float | Array = 1.0,
    forget: float | Array = 1.0,
) -> NIW:
    """Conjugate NIW update of every state with weight w_j = eta q(s = j) on observation o (O,).

    After forgetting (kappa, dof, scatter scaled by omega): kappa' = kappa + w,
    mean' = (kappa mean + w o) / kappa', dof' = dof + w,
    scatter' = scatter + (kappa w / kappa') (o - mean)(o - mean)^T.
    """
    s, d = np.shape(niw.mean)
    if np.shape(o) != (d,) or np.shape(posterior) != (s,):
        raise ValueError(
            f"o must have shape (O,) = ({d},) and posterior (S,) = ({s},), got "
            f"{np.shape(o)} and {np.shape(posterior)}"
        )
    _check_rates(lr, forget)
    w = lr * posterior
    kappa0 = forget * niw.kappa
    kappa = kappa0 + w
    diff = o[None, :] - niw.mean  # (S, O)
    mean = niw.mean + (w / kappa)[:, None] * diff
    gain = kappa0 * w / kappa
    scatter = forget * niw.scatter + gain[:, None, None] * diff[:, :, None] * diff[:, None, :]
    return NIW(kappa=kappa, mean=mean, dof=forget * niw.dof + w, scatter=scatter)


def niw_expected_obs(niw: NIW) -> GaussianObs:
    """The Gaussian observation model at the NIW posterior means: N(mean_j, E[Sigma_j])."""
    d = niw.mean.shape[-1]
    covs = niw.scatter / (niw.dof - d - 1.0)[:, None, None]
    return gaussian_obs(niw.mean, covs)


def _check_counts(name: str, p: Array, x: Array) -> None:
    if np.shape(p) != np.shape(x):
        raise ValueError(
            f"{name} must have the shape of its counts {np.shape(p)}, got {np.shape(x)}"
        )


def _learn_counts(p: Array, x: Array, lr: float | Array, forget: float | Array) -> Array:
    # zero concentrations are structural: nothing is added there, whatever the evidence
    return forget * p + lr * jnp.where(p > 0, x, 0.0)


def learn_preferences(
    p_c: Array, outcome: Array, *, lr: float | Array = 1.0, forget: float | Array = 1.0
) -> Array:
    """Dirichlet update of one modality's preferences, p_C (O,) <- omega p_C + eta o.

    Args:
      p_c: (O,) concentrations; ``log_dirichlet_mean(p_c)`` is the learned log C.
      outcome: () int outcome index (out of range: nothing learned), or (O,) a distribution.
    """
    if np.ndim(p_c) != 1:
        raise ValueError(f"p_c must have shape (O,), got shape {np.shape(p_c)}")
    _check_rates(lr, forget)
    o = _as_distribution(outcome, np.shape(p_c)[0], p_c.dtype)
    return _learn_counts(p_c, o, lr, forget)


def learn_initial(
    p_d: Array, posterior: Array, *, lr: float | Array = 1.0, forget: float | Array = 1.0
) -> Array:
    """Dirichlet update of the initial-state prior, p_D <- omega p_D + eta q_1(s).

    Args:
      p_d: (S,) counts of one factor, or (F, S) of a factorised model (any shape works).
      posterior: q(s) at the first step, the shape of p_d (filtered, or smoothed over an
        episode, e.g. ``aifjax.hmm.smooth(...).smoothed[0]``).
    """
    _check_counts("posterior", p_d, posterior)
    _check_rates(lr, forget)
    return _learn_counts(p_d, posterior, lr, forget)


def learn_habits(
    p_e: Array, q_pi: Array, *, lr: float | Array = 1.0, forget: float | Array = 1.0
) -> Array:
    """Dirichlet update of the habit over policies, p_E (P,) <- omega p_E + eta q(pi).

    ``log_dirichlet_mean(p_e)`` is the learned log E of q(pi) = softmax(-gamma G + log E).
    """
    if np.ndim(p_e) != 1:
        raise ValueError(f"p_e must have shape (P,), got shape {np.shape(p_e)}")
    _check_counts("q_pi", p_e, q_pi)
    _check_rates(lr, forget)
    return _learn_counts(p_e, q_pi, lr, forget)


def log_dirichlet_mean(p: Array, axis: int = -1) -> Array:
    """log of the Dirichlet mean of p over ``axis``, clipped at machine epsilon (as pymdp's logs).

    The learned log preference (pymdp's C) from p_C, or log habit (log E) from p_E.
    """
    return jnp.log(jnp.clip(dirichlet_mean(p, axis), _TINY))


class PriorCounts(NamedTuple):
    """Dirichlet counts of a categorical POMDP's C, D and E (``aifjax.mdp``); None: not learned.

    The learned values replace the model's: log C = ``log_dirichlet_mean(p_c[m])``, D =
    ``dirichlet_mean(p_d[f])``, log E = ``log_dirichlet_mean(p_e)``.
    """

    p_c: tuple[Array | None, ...] | None = None  # (O_m,) per modality
    p_d: tuple[Array | None, ...] | None = None  # (S_f,) per factor
    p_e: Array | None = None  # (P,) over the agent's policies


def learn_prior_counts(
    counts: PriorCounts,
    obs: Array,
    qs: tuple[Array, ...],
    q_pi: Array,
    first: Array,
    *,
    lr_c: float | Array = 1.0,
    lr_d: float | Array = 1.0,
    lr_e: float | Array = 1.0,
    forget: float | Array = 1.0,
) -> PriorCounts:
    """One step of C, D and E learning: p_C from the outcomes obs (M,), p_E from q(pi) (P,), and,
    when ``first`` (() bool, the episode's first step), p_D from the posteriors qs (S_f,)."""

    def each(ps, xs, fn):
        if ps is None:
            return None
        return tuple(p if p is None else fn(p, x) for p, x in zip(ps, xs, strict=True))

    p_c = each(counts.p_c, obs, lambda p, o: learn_preferences(p, o, lr=lr_c, forget=forget))
    p_d = each(
        counts.p_d,
        qs,
        lambda p, q: jnp.where(first, learn_initial(p, q, lr=lr_d, forget=forget), p),
    )
    p_e = None if counts.p_e is None else learn_habits(counts.p_e, q_pi, lr=lr_e, forget=forget)
    return PriorCounts(p_c, p_d, p_e)


def apply_prior_counts(model, counts: PriorCounts | None):
    """The model (an ``aifjax.mdp.DiscreteModel``) with its learned C and D in place."""
    if counts is None:
        return model
    if counts.p_c is not None:
        model = model._replace(
            log_c=tuple(
                c if p is None else log_dirichlet_mean(p)
                for c, p in zip(model.log_c, counts.p_c, strict=True)
            )
        )
    if counts.p_d is not None:
        model = model._replace(
            initial=tuple(
                d if p is None else dirichlet_mean(p)
                for d, p in zip(model.initial, counts.p_d, strict=True)
            )
        )
    return model
