"""Checks: bad input raises ``ValueError`` naming the field and its shape.

Construction-time checks run on concrete arrays (numpy), once, when a model is built. A builder
called inside ``jit`` (on tracers) still checks shapes and dtypes, and skips the value checks
(``is_concrete``). Under ``jit`` values are checked by ``check_model`` / ``check_observation``
(and the agents' ``validate=True``) through ``jax.experimental.checkify``: wrap the function with
``checked``. Where nothing is checked under jit: a categorical outcome out of range gives NaN
beliefs (never a clamped index); a covariance that is not positive definite gives NaN
log-densities and information gains.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import checkify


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


# Checks under jit. ``require`` raises ``ValueError`` on concrete values at once; on traced ones
# it emits ``jax.experimental.checkify.check``, which needs the function to be wrapped with
# ``checked`` (a plain ``jit`` refuses to lower an unwrapped check, naming checkify).


def require(pred: object, message: str) -> None:
    """Assert ``pred`` (a bool array): ``ValueError(message)`` now when concrete and false, or a
    ``checkify`` check (reported by ``checked``) when traced."""
    if is_concrete(pred):
        if not bool(np.all(np.asarray(pred))):
            raise ValueError(message)
        return
    checkify.check(jnp.all(pred), message)


def checked(fn: Callable, errors: frozenset | None = None) -> Callable:
    """``fn`` functionalised by ``checkify``: ``err, out = checked(fn)(*args)`` (``jax.jit`` it
    freely), then ``err.throw()`` raises the first failed check by its message (outside jit).

    What is checked under jit: ``check_model``, ``check_observation`` and the agents' steps with
    ``validate=True``. Shapes, dtypes and the constructors' checks are Python-time and need no
    wrapping. ``errors``: checkify's error sets (default ``checkify.user_checks``; add
    ``checkify.nan_checks``, ...).
    """
    return checkify.checkify(fn, errors=checkify.user_checks if errors is None else errors)


def _tol(x: jax.Array) -> float:
    return 1e-4 if x.dtype == jnp.float32 else 1e-8


def _stochastic(name: str, x: object, axis: int) -> None:
    x = jnp.asarray(x)
    require(jnp.all(x >= 0), f"{name} (shape {x.shape}) has a negative entry")
    dev = jnp.max(jnp.abs(jnp.sum(x, axis=axis) - 1.0))
    require(dev <= _tol(x), f"{name} (shape {x.shape}) does not sum to 1 along axis {axis}")


def _positive_definite(name: str, covs: object) -> None:
    c = jnp.asarray(covs)
    sym = jnp.max(jnp.abs(c - jnp.swapaxes(c, -1, -2))) <= 1e-6 * jnp.max(jnp.abs(c))
    require(sym, f"{name} (shape {c.shape}) is not symmetric")
    lo = jnp.linalg.eigvalsh(c)[..., 0]
    require(jnp.all(lo > 0), f"{name} (shape {c.shape}) is not positive definite")


def _obs_model(name: str, obs: object) -> None:
    if hasattr(obs, "covs"):
        _positive_definite(f"{name}.covs", obs.covs)
    else:
        _stochastic(f"{name}.matrix", obs.matrix, -2)


def check_model(model: object) -> None:
    """Value checks of a ``Model`` or ``DiscreteModel`` (probabilities nonnegative and
    normalised, covariances symmetric positive definite) usable under jit with ``checked``;
    on concrete arrays a ``ValueError`` naming the field."""
    if hasattr(model, "likelihoods"):  # a DiscreteModel (aifjax.mdp; not imported: a cycle)
        for m, a in enumerate(model.likelihoods):
            if hasattr(a, "covs"):
                _positive_definite(f"likelihoods[{m}].covs", a.covs)
            else:
                _stochastic(f"likelihoods[{m}]", a, 0)
        for f, b in enumerate(model.transitions):
            _stochastic(f"transitions[{f}]", b, -1)
        for f, d in enumerate(model.initial):
            _stochastic(f"initial[{f}]", d, -1)
        return
    _obs_model("obs", model.obs)
    _stochastic("transitions", model.transitions, -1)
    _stochastic("initial", model.initial, -1)


def check_observation(model: object, obs: object) -> None:
    """Step-time checks of an observation: shapes (always, ``ValueError``) and, usable under jit
    with ``checked``, categorical outcomes in [0, O) and Gaussian observations finite."""
    if hasattr(model, "likelihoods"):
        st = model.structure
        if len(obs) != len(st.num_obs):
            raise ValueError(f"obs must hold one outcome per modality, {len(st.num_obs)}")
        for m, (a, o) in enumerate(zip(model.likelihoods, obs, strict=True)):
            if hasattr(a, "covs"):
                d = a.means.shape[-1]
                check_shape(f"obs[{m}]", o, (d,), "O")
                require(jnp.all(jnp.isfinite(jnp.asarray(o))), f"obs[{m}] is not finite")
            else:
                n = st.num_obs[m]
                check_shape(f"obs[{m}]", o, (), "")
                require((o >= 0) & (o < n), f"obs[{m}] is not an outcome in [0, {n})")
        return
    f = model.transitions.shape[0]
    if hasattr(model.obs, "covs"):
        check_shape("obs", obs, (f, model.obs.means.shape[-1]), "F, O")
        require(jnp.all(jnp.isfinite(jnp.asarray(obs))), "obs is not finite")
    else:
        n = model.obs.matrix.shape[-2]
        check_shape("obs", obs, (f,), "F")
        o = jnp.asarray(obs)
        require(jnp.all((o >= 0) & (o < n)), f"obs holds an outcome outside [0, {n})")


def check_step(model: object, obs: object) -> None:
    """``check_model`` and ``check_observation`` together (the agents' ``validate`` step)."""
    check_model(model)
    check_observation(model, obs)
