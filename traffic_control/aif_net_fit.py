"""Learning the network AIF's generative model from labelled ticks (offline numpy, no I/O).

A sample is one (light l, green phase p, tick t): its feature vector o (the phase's summed lane
measurements, `aif_net.phase_features`) and its label measurement n (`FitSettings.label`: the
phase's RESCO queue or detected count, summed the same way). Its level is the bin j with
edges[j] <= n < edges[j + 1] (quantile edges or given ones, `FitSettings.bins`).

- Likelihood, shared by every factor of the map: one Gaussian per level, the sample mean and
  covariance of the samples of that level (`aifjax.fitting.fit_gaussians`) plus a ridge; a level
  with fewer than ``min_samples`` samples borrows the nearest populated level's Gaussian with its
  count coordinate shifted by the difference of the two bins' lower edges.
- Transitions, per light and phase and condition c in (green, entering, leaving, red) of the pair
  (shown green at t, shown green at t + 1) (`transition_condition`): counted level changes
  n[l, p, c, i, j], and the Dirichlet posterior mean
      B[l, p, c, i, :] = (n[l, p, c, i, :] + alpha + beta K_c[i, :]) / sum(...)
  with alpha = ``prior`` per entry and beta = ``pooled_prior`` pseudo-counts spread as K_c, the
  row-normalised kernel of condition c pooled over every light and phase of the map.
  Padded phases get the identity (their factor never moves).

Shapes: R runs, T ticks, L lights, P phases, O features, K levels, C = 4 conditions.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from aifjax.fitting import fit_gaussians
from traffic_control.aif_net_config import FitSettings

GREEN, ENTER, LEAVE, RED = 0, 1, 2, 3
CONDITIONS = ("green", "entering", "leaving", "red")


def transition_condition(xp, current, action, phase, yellow_ca):
    """The condition of phase ``phase``'s factor when the light goes from showing green
    ``current`` (-1: none) to green ``action``: GREEN (it stays green), ENTER (it is switched to,
    through a yellow), LEAVE (it is switched away from, through a yellow), RED. A switch without a
    yellow (RESCO's direct switches) enters as GREEN and leaves as RED. ``yellow_ca``: whether
    the switch current -> action shows a yellow. Broadcasts; ``xp`` is numpy or jax.numpy."""
    on = action == phase
    was = current == phase
    enter = xp.where(yellow_ca & (current >= 0), ENTER, GREEN)
    enter = xp.where(current < 0, ENTER, enter)
    leave = xp.where(yellow_ca, LEAVE, RED)
    return xp.where(on, xp.where(was, GREEN, enter), xp.where(was, leave, RED))


def level_edges(counts: np.ndarray, settings: FitSettings) -> np.ndarray:
    """(K + 1,) bin edges: the given ones, or the quantiles j / K of the counts, rounded up and
    made strictly increasing (integer counts), with the last edge open (1e9)."""
    k = settings.levels
    if settings.bins != "quantile":
        return np.asarray(settings.bins, np.float64)
    q = np.ceil(np.quantile(np.asarray(counts, np.float64), np.arange(k) / k))
    edges = np.empty(k + 1)
    edges[0] = min(0.0, q[0])
    for j in range(1, k):
        edges[j] = max(q[j], edges[j - 1] + 1.0)
    edges[k] = 1e9
    return edges


def levels_of(count: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Level index of each count (clipped into the bins)."""
    j = np.searchsorted(edges, np.asarray(count, np.float64), side="right") - 1
    return np.clip(j, 0, len(edges) - 2).astype(np.int64)


def fit_likelihood(
    samples: np.ndarray, levels: np.ndarray, edges: np.ndarray, settings: FitSettings,
    count_dim: int | None,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(means (K, O), covs (K, O, O)) of the level-labelled samples (N, O)."""
    k = settings.levels
    o = samples.shape[1]
    have = np.bincount(levels, minlength=k) >= settings.min_samples
    if not have.any():
        raise ValueError(
            f"no level has {settings.min_samples} samples ({samples.shape[0]} samples in all)"
        )
    keep = have[levels]
    relabel = np.cumsum(have) - 1
    fitted = fit_gaussians(
        samples[keep], relabel[levels[keep]], int(have.sum()), min_samples=settings.min_samples,
        ridge=settings.ridge, dtype=np.float64,
    )  # fmt: skip
    means, covs = np.zeros((k, o)), np.zeros((k, o, o))
    populated = np.flatnonzero(have)
    for j in range(k):
        src = populated[np.argmin(np.abs(populated - j))]
        means[j] = np.asarray(fitted.means)[relabel[src]]
        covs[j] = np.asarray(fitted.covs)[relabel[src]]
        if src != j and count_dim is not None:
            means[j, count_dim] += edges[j] - edges[src]
    return means, covs


def fit_network_model(
    features: Sequence[np.ndarray],
    counts: Sequence[np.ndarray],
    phases: Sequence[np.ndarray],
    valid: np.ndarray,
    yellow: np.ndarray,
    settings: FitSettings,
    count_dim: int | None = 0,
) -> dict[str, np.ndarray]:
    """The fitted arrays of one map from R runs.

    Args:
      features: per run (T, L, P, O) each phase's feature vector at each tick.
      counts: per run (T, L, P) each phase's label measurement (binned into its level).
      phases: per run (T, L) the green shown at each tick (-1: none).
      valid: (L, P) bool the real (and observed) phases.
      yellow: (L, P, P) bool whether the switch i -> j shows a yellow.
      count_dim: the feature index of the label (for shifting a borrowed level), or None.

    Returns a dict of: edges (K + 1,), means (K, O), covs (K, O, O), initial (K,) the pooled
    level frequencies, state_load (K,) the mean label of each level, counts (L, P, C, K, K) the
    counted level changes, transitions (L, P, C, K, K) the posterior means, samples ().
    """
    valid = np.asarray(valid, bool)
    yellow = np.asarray(yellow, bool)
    n_l, n_p = valid.shape
    k = settings.levels
    all_counts = np.concatenate([np.asarray(c)[:, valid] for c in counts])
    edges = level_edges(all_counts, settings)
    samples = np.concatenate([np.asarray(f)[:, valid] for f in features]).reshape(
        -1, np.shape(features[0])[-1]
    )
    labels = levels_of(all_counts.reshape(-1), edges)
    means, covs = fit_likelihood(samples, labels, edges, settings, count_dim)
    freq = np.bincount(labels, minlength=k).astype(np.float64)
    initial = (freq + 1.0) / (freq + 1.0).sum()
    load = np.bincount(labels, weights=all_counts.reshape(-1), minlength=k)
    state_load = np.where(freq > 0, load / np.maximum(freq, 1.0), means[:, count_dim or 0])
    if count_dim is None:
        state_load = np.where(freq > 0, state_load, edges[:-1])

    n = np.zeros((n_l, n_p, 4, k, k))
    li, pi = np.meshgrid(np.arange(n_l), np.arange(n_p), indexing="ij")
    for c_run, ph in zip(counts, phases, strict=True):
        ph = np.asarray(ph)
        lv = levels_of(np.asarray(c_run), edges)  # (T, L, P)
        cur, nxt = ph[:-1], ph[1:]  # (T-1, L)
        ok = nxt >= 0
        yca = yellow[li[None, :, 0], np.maximum(cur, 0), np.maximum(nxt, 0)]  # (T-1, L)
        cond = transition_condition(np, cur[..., None], nxt[..., None], pi[None], yca[..., None])
        use = ok[..., None] & valid[None]
        t_idx = np.nonzero(use)
        np.add.at(
            n,
            (li[None].repeat(len(cur), 0)[t_idx], pi[None].repeat(len(cur), 0)[t_idx],
             cond[t_idx], lv[:-1][t_idx], lv[1:][t_idx]),
            1.0,
        )  # fmt: skip
    pooled = n.sum(axis=(0, 1)) + 1e-3  # (C, K, K)
    pooled /= pooled.sum(axis=-1, keepdims=True)
    conc = n + settings.prior + settings.pooled_prior * pooled[None, None]
    trans = conc / conc.sum(axis=-1, keepdims=True)
    trans = np.where(valid[:, :, None, None, None], trans, np.eye(k))
    return {
        "edges": edges,
        "means": means,
        "covs": covs,
        "initial": initial,
        "state_load": state_load,
        "counts": n,
        "transitions": trans,
        "samples": np.asarray(samples.shape[0]),
    }
