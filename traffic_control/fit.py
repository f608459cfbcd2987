"""Fitting the traffic likelihood from labelled simulator ticks (SPEC 6.1), offline numpy.

The published MEANS and SIGMAS were fitted from ticks of a rule-based run binned into six count
regimes. Here: each tick's sample is (count, CO2 in the bridge's mg/s, bus count); it is labelled
by the bin of a count (by default the sample's own count; pass ``label_count`` to bin by, e.g., the
true count) with bins [edge_j, edge_{j+1}); the observation is scaled into the model's units
(CO2 * co2_scale) and `aifjax.fitting.fit_gaussians` fits one Gaussian per state. The result goes
back into a model dict (same layout as configs/models/paper.toml), which
``traffic_control.model_file.write_model`` writes as TOML.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

import numpy as np

from aifjax.fitting import fit_gaussians


def label_by_count(count: np.ndarray, edges: np.ndarray | tuple[float, ...]) -> np.ndarray:
    """(N,) state index j with edges[j] <= count < edges[j + 1]; out of range raises."""
    count = np.asarray(count, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.float64)
    if count.ndim != 1:
        raise ValueError(f"count must have shape (N,), got {count.shape}")
    if edges.ndim != 1 or edges.size < 2 or not np.all(np.diff(edges) > 0):
        raise ValueError(f"edges must be strictly increasing with >= 2 entries, got {edges}")
    labels = np.searchsorted(edges, count, side="right") - 1
    bad = (labels < 0) | (labels >= edges.size - 1)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(
            f"count[{i}] = {count[i]:g} lies outside the bins [{edges[0]:g}, {edges[-1]:g})"
        )
    return labels.astype(np.int64)


def fit_likelihood(
    samples: np.ndarray,
    edges: np.ndarray | tuple[float, ...],
    *,
    label_count: np.ndarray | None = None,
    co2_scale: float = 1e-3,
    ridge: float = 0.0,
    min_samples: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(means (S, 3), sigmas (S, 3, 3)) in model units from samples (N, 3) in bridge units.

    Raises ValueError naming the state when a bin has too few samples or a singular covariance.
    """
    x = np.asarray(samples, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"samples must have shape (N, 3) = (count, co2 mg/s, bus), got {x.shape}")
    labels = label_by_count(x[:, 0] if label_count is None else label_count, edges)
    if labels.shape[0] != x.shape[0]:
        raise ValueError(f"label_count must have shape (N,) = ({x.shape[0]},), got {labels.shape}")
    scaled = x * np.array([1.0, co2_scale, 1.0])
    obs = fit_gaussians(
        scaled, labels, len(edges) - 1, min_samples=min_samples, ridge=ridge, dtype=np.float64
    )
    return np.asarray(obs.means), np.asarray(obs.covs)


def fitted_model_dict(
    base: Mapping[str, Any],
    means: np.ndarray,
    sigmas: np.ndarray,
    *,
    name: str,
    edges: np.ndarray | tuple[float, ...],
    preference_cov_from_state0: bool = True,
) -> dict[str, Any]:
    """A copy of the model dict ``base`` with the fitted likelihood (and, as in the paper,
    Sigma* = the first state's covariance) and the bin edges recorded under [fit]."""
    out = copy.deepcopy(dict(base))
    model = dict(out["model"])
    model["name"] = name
    model["means"] = np.asarray(means, dtype=np.float64).tolist()
    model["sigmas"] = np.asarray(sigmas, dtype=np.float64).tolist()
    if preference_cov_from_state0:
        pref = dict(model["preference"])
        pref["cov"] = np.asarray(sigmas[0], dtype=np.float64).tolist()
        model["preference"] = pref
    out["model"] = model
    fit = dict(out.get("fit", {}))
    fit["count_bin_edges"] = [float(e) for e in edges]
    out["fit"] = fit
    return out
