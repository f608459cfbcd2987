"""Fitting state-conditional Gaussians from labelled samples (offline, numpy; not jit-able).

For each state j: mean_j = the sample mean of the samples labelled j, cov_j = their unbiased
sample covariance (ddof = 1), optionally plus ``ridge`` * I. Shapes: N samples, O dimensions,
S states.
"""

from __future__ import annotations

import numpy as np

from aifjax.observation import gaussian_obs
from aifjax.types import Array, GaussianObs


def fit_gaussians(
    samples: Array,
    labels: Array,
    num_states: int,
    *,
    min_samples: int | None = None,
    ridge: float = 0.0,
    dtype: np.dtype | type | None = None,
) -> GaussianObs:
    """Fit one Gaussian per state from labelled samples.

    Args:
      samples: (N, O) observations.
      labels: (N,) integer state of each sample, in [0, num_states).
      num_states: S.
      min_samples: the fewest samples a state may have (default O + 1, the least for a
        nonsingular sample covariance).
      ridge: added to every covariance's diagonal (>= 0).
      dtype: floating dtype of the result (default: that of ``samples``, float64 for integers).

    Raises:
      ValueError: shapes disagree, labels out of range, a state has fewer than ``min_samples``
        samples, or a fitted covariance is singular (not positive definite).
    """
    x = np.asarray(samples)
    y = np.asarray(labels)
    if x.ndim != 2:
        raise ValueError(f"samples must have shape (N, O), got shape {x.shape}")
    n, o = x.shape
    if y.shape != (n,):
        raise ValueError(f"labels must have shape (N,) = ({n},), got shape {y.shape}")
    if not np.issubdtype(y.dtype, np.integer):
        raise ValueError(f"labels must be integers, got dtype {y.dtype}")
    if num_states < 1:
        raise ValueError(f"num_states must be >= 1, got {num_states}")
    if n and (y.min() < 0 or y.max() >= num_states):
        raise ValueError(f"labels must lie in [0, {num_states}), got range [{y.min()}, {y.max()}]")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"samples (shape {x.shape}) contain non-finite values")
    if ridge < 0:
        raise ValueError(f"ridge must be >= 0, got {ridge}")
    if dtype is None:
        dtype = x.dtype if np.issubdtype(x.dtype, np.floating) else np.float64
    need = o + 1 if min_samples is None else int(min_samples)
    need = max(need, 2)
    x64 = x.astype(np.float64)
    means = np.zeros((num_states, o))
    covs = np.zeros((num_states, o, o))
    for j in range(num_states):
        xj = x64[y == j]
        if xj.shape[0] < need:
            raise ValueError(
                f"state {j} has {xj.shape[0]} samples; at least {need} are needed "
                f"(samples shape {x.shape})"
            )
        means[j] = xj.mean(axis=0)
        cov = np.atleast_2d(np.cov(xj, rowvar=False, ddof=1)) + ridge * np.eye(o)
        eig = np.linalg.eigvalsh(cov)
        if not eig[0] > 1e-12 * max(eig[-1], 1e-300):
            raise ValueError(
                f"state {j}: the fitted covariance (shape {cov.shape}) is singular "
                f"(smallest eigenvalue {eig[0]:.3g}); add a ridge or more varied samples"
            )
        covs[j] = cov
    return gaussian_obs(means.astype(dtype), covs.astype(dtype))
