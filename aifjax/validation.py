"""Construction-time checks: bad input raises ``ValueError`` naming the field and its shape.

These run on concrete arrays (numpy), once, when a model is built. A builder called inside ``jit``
(on tracers) still checks shapes and dtypes, and skips the value checks (``is_concrete``).
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import numpy as np


def _idx(a: object) -> tuple[int, ...]:
    return tuple(int(i) for i in np.atleast_1d(np.asarray(a)))


def is_concrete(*xs: object) -> bool:
    """True when none of ``xs`` is a JAX tracer (value checks are possible)."""
    return not any(isinstance(x, jax.core.Tracer) for x in xs)


def check_ndim(name: str, x: object, ndim: int, letters: str) -> None:
    shape = np.shape(x)
    if len(shape) != ndim:
        raise ValueError(f"{name} must have shape ({letters}) ({ndim} axes), got shape {shape}")


def check_shape(name: str, x: object, expected: Sequence[int | None], letters: str) -> None:
    """``expected`` entries of ``None`` match any size."""
    shape = tuple(np.shape(x))
    ok = len(shape) == len(expected) and all(
        e is None or e == s for e, s in zip(expected, shape, strict=True)
    )
    if not ok:
        want = tuple("?" if e is None else e for e in expected)
        raise ValueError(f"{name} must have shape ({letters}) = {want}, got shape {shape}")


def check_floating(name: str, x: object) -> None:
    # read the dtype without converting: x may be a tracer (a builder called under jit)
    dtype = x.dtype if hasattr(x, "dtype") else np.asarray(x).dtype
    if not np.issubdtype(dtype, np.floating):
        raise ValueError(f"{name} must be a floating-point array, got dtype {dtype}")


def check_finite(name: str, x: object) -> None:
    a = np.asarray(x)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} (shape {a.shape}) contains non-finite values")


def check_stochastic(name: str, x: object, axis: int, atol: float | None = None) -> None:
    """Entries in [0, 1] that sum to 1 along ``axis``."""
    a = np.asarray(x)
    if atol is None:
        atol = 1e-4 if a.dtype == np.float32 else 1e-8
    check_finite(name, a)
    if np.any(a < 0):
        bad = np.argwhere(a < 0)[0]
        raise ValueError(f"{name} (shape {a.shape}) has a negative entry at index {_idx(bad)}")
    sums = a.sum(axis=axis)
    if not np.allclose(sums, 1.0, atol=atol, rtol=0):
        bad = np.argwhere(~np.isclose(sums, 1.0, atol=atol, rtol=0))[0]
        raise ValueError(
            f"{name} (shape {a.shape}) must sum to 1 along axis {axis}; "
            f"the slice at index {_idx(bad)} sums to {sums[_idx(bad)]:.6g}"
        )


def check_positive_definite(name: str, covs: object) -> None:
    """``covs`` (..., O, O): symmetric and positive definite in every slice."""
    a = np.asarray(covs, dtype=np.float64)
    check_finite(name, a)
    if a.ndim < 2 or a.shape[-1] != a.shape[-2]:
        raise ValueError(f"{name} must be square in its last two axes, got shape {a.shape}")
    lead = a.shape[:-2]

    def where(mask: np.ndarray) -> str:
        if not lead:
            return ""
        return f" at index {_idx(np.argwhere(mask)[0])}"

    flat = a.reshape(-1, *a.shape[-2:])
    asym = np.abs(flat - np.swapaxes(flat, -1, -2)).max(axis=(-1, -2)).reshape(lead)
    scale = np.abs(flat).max(axis=(-1, -2)).reshape(lead)
    bad = asym > 1e-6 * np.maximum(scale, 1e-300)
    if np.any(bad):
        raise ValueError(f"{name} (shape {a.shape}) is not symmetric{where(bad)}")
    eig = np.linalg.eigvalsh(flat)
    lo = eig[:, 0].reshape(lead)
    hi = eig[:, -1].reshape(lead)
    bad = ~(lo > 1e-12 * np.maximum(hi, 1e-300))
    if np.any(bad):
        smallest = float(lo[tuple(np.argwhere(bad)[0])]) if lead else float(lo)
        raise ValueError(
            f"{name} (shape {a.shape}) is not positive definite{where(bad)} "
            f"(smallest eigenvalue {smallest:.3g})"
        )
