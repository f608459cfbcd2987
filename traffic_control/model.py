"""The paper's generative model as a validated pytree (SPEC 6.1), built from a plain dict.

No I/O here: `model_from_dict` takes the dict a TOML file parses into (`traffic_control.model_file`
reads the file through the config layer) and returns a `TrafficModel` whose leaves are arrays,
plus the per-mode settings as frozen dataclasses (structure, closed over by the controllers). An
error is a `sumo_bridge.config.ConfigError` naming the source and the offending field.

Shapes: D = 2 directions (NS, EW), A = 2 actions, S = 6 states, O = 3 observation dimensions.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aifjax.model import make_model
from aifjax.observation import gaussian_obs
from aifjax.preference import gaussian_log_preference
from aifjax.rollout import RolloutConfig
from aifjax.types import Model
from sumo_bridge.config import ConfigError
from traffic_control.types import NUM_ACTIONS

Array = jax.Array

NUM_DIRECTIONS = 2
DIRECTION_NAMES = ("NS", "EW")
MI_ESTIMATORS = ("kl", "bhattacharyya", "mean")
# The paper model's greedy rollouts repeat exactly with period 4 after ~160 of 500 steps: the
# controllers check for a repeat at lag 8 from step 176 (RolloutConfig.cycle).
CYCLE_LAG, CYCLE_FROM = 8, 176


class TrafficModel(NamedTuple):
    """Per-direction generative model (SPEC 6.1). Leaves only; sizes follow from the shapes."""

    means: Array  # (S, O) likelihood means, o | s_j ~ N(means[j], sigmas[j])
    sigmas: Array  # (S, O, O) likelihood covariances
    initial_belief: Array  # (D, S)
    t_red: Array  # (D, S, S) row = from state, for the direction that has red
    t_green: Array  # (D, S, S) for the direction that has green
    pref_mean: Array  # (O,) mu*
    pref_cov: Array  # (O, O) Sigma*
    gamma: Array  # () discount
    lam: Array  # () weight of the epistemic term (lambda)
    co2_scale: Array  # () multiplies the bridge's CO2 (mg/s) into the model's unit (g/s)


WEIGHTINGS = ("own", "crossed")
EV_KINDS = ("info_gain", "kl_prior")
LOAD_KINDS = ("expected", "observed")


def _check_choice(field: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{field} must be one of {choices}, got {value!r}")


def _check_bool(field: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise ValueError(f"{field} must be a bool, got {value!r}")


@dataclasses.dataclass(frozen=True)
class Differences:
    """Where the published implementation departs from the paper (SPEC 8), one setting each; the
    defaults are the published code's. Shared by both AIF modes (``aif`` sets the paper's).

    weights: "crossed" (PV_EW weighs NS's score by the EW share and EW's by the NS share, as
      published) or "own" (each direction weighted by its own load share, Eq. 4).
    ev: "kl_prior" (KL of the clipped predicted belief from the comparison belief, no observation
      model, as published) or "info_gain" (the expected information gain, Eq. 3).
    rescale: divide PV and EV per step by |their sum over the two actions| (published).
    lagged: the greedy continuation applies the previous step's argmin (published) instead of the
      argmin at the current belief.
    guards: the 1e-300 guards (posterior prior, load-share and rescaling denominators) and the
      max-shift of the published filter; False: exact log-space filtering, equal shares at zero
      load, a zero rescaling sum left alone.
    carried_prior: the KL's first comparison belief is the carried pre-observation prior p
      (published); False: this tick's posterior r (only matters with ev = "kl_prior").
    loads: the load-share weights along the rollout: "expected" (expected counts under the
      predicted belief after the first step, SPEC 6.3) or "observed" (this tick's observed shares
      held along the rollout).
    mi_estimator: the information-gain estimator (with ev = "info_gain").
    """

    weights: str = "crossed"
    ev: str = "kl_prior"
    rescale: bool = True
    lagged: bool = True
    guards: bool = True
    carried_prior: bool = True
    loads: str = "expected"
    mi_estimator: str = "kl"

    def check(self, mode: str) -> None:
        _check_choice(f"modes.{mode}.weights", self.weights, WEIGHTINGS)
        _check_choice(f"modes.{mode}.ev", self.ev, EV_KINDS)
        _check_choice(f"modes.{mode}.loads", self.loads, LOAD_KINDS)
        _check_choice(f"modes.{mode}.mi_estimator", self.mi_estimator, MI_ESTIMATORS)
        for name in ("rescale", "lagged", "guards", "carried_prior"):
            _check_bool(f"modes.{mode}.{name}", getattr(self, name))

    def differences(self) -> Differences:
        """These settings' SPEC 8 part alone."""
        return Differences(
            **{f.name: getattr(self, f.name) for f in dataclasses.fields(Differences)}
        )


# The published code's choices; the paper's (``aif``'s defaults before a setting changes them).
PUBLISHED = Differences()
PAPER = Differences(
    weights="own", ev="info_gain", rescale=False, lagged=False, guards=False, carried_prior=False
)


@dataclasses.dataclass(frozen=True)
class ReferenceSettings(Differences):
    """Structure of the reference-compatible mode (SPEC 6.2); the defaults reproduce the
    published decisions bit for bit, each SPEC 8 difference can be turned toward the paper."""

    horizon: int = 500

    def __post_init__(self) -> None:
        _check_int("modes.aif_reference.horizon", self.horizon, 1)
        self.check("aif_reference")


@dataclasses.dataclass(frozen=True)
class PaperSettings(Differences):
    """Structure of the paper-faithful mode (SPEC 6.3): the paper's choice of every SPEC 8
    difference by default, plus the policy's horizon, depth and discount.

    gamma: the discount, None = the model's ``policy.gamma``.
    switch_cost: a lost-time fraction in the transitions: in a predicted step whose action differs
      from the previous one, the direction given green moves with (1 - c) T_green + c T_red
      (the yellow and start-up time of a switch); 0 = none (the paper).
    """

    weights: str = "own"
    ev: str = "info_gain"
    rescale: bool = False
    lagged: bool = False  # True (the published continuation) gridlocks: see traffic_control.aif
    guards: bool = False
    carried_prior: bool = False
    loads: str = "expected"
    horizon: int = 500
    depth: int = 1
    gamma: float | None = None
    switch_cost: float = 0.0

    def __post_init__(self) -> None:
        _check_int("modes.aif.horizon", self.horizon, 1)
        _check_int("modes.aif.depth", self.depth, 1)
        if self.depth > min(self.horizon, 12):
            raise ValueError(
                f"modes.aif.depth must be <= min(horizon, 12), got {self.depth} "
                f"(horizon {self.horizon})"
            )
        self.check("aif")
        if self.gamma is not None and (
            isinstance(self.gamma, bool)
            or not isinstance(self.gamma, int | float)
            or not 0.0 < self.gamma <= 1.0
        ):
            raise ValueError(
                f"modes.aif.gamma must be a number in (0, 1] or absent, got {self.gamma!r}"
            )
        if (
            isinstance(self.switch_cost, bool)
            or not isinstance(self.switch_cost, int | float)
            or not 0.0 <= self.switch_cost <= 1.0
        ):
            raise ValueError(
                f"modes.aif.switch_cost must be a number in [0, 1], got {self.switch_cost!r}"
            )


@dataclasses.dataclass(frozen=True)
class FitSettings:
    """Count regime edges for fitting a model from labelled ticks (SPEC 6.1)."""

    count_bin_edges: tuple[float, ...] = (0.0, 6.0, 12.0, 18.0, 24.0, 32.0, 1.0e9)

    def __post_init__(self) -> None:
        edges = np.asarray(self.count_bin_edges, dtype=float)
        if edges.ndim != 1 or edges.size < 2 or not np.all(np.diff(edges) > 0):
            raise ValueError(
                f"fit.count_bin_edges must be a strictly increasing list of >= 2 numbers, "
                f"got {self.count_bin_edges!r}"
            )


@dataclasses.dataclass(frozen=True)
class ModelSpec:
    """Everything a model file holds: the pytree and the settings of each mode."""

    name: str
    states: tuple[str, ...]
    model: TrafficModel
    reference: ReferenceSettings
    paper: PaperSettings
    fit: FitSettings


def _check_int(field: str, value: Any, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{field} must be an integer >= {minimum}, got {value!r}")


def _array(d: Mapping[str, Any], key: str, prefix: str, shape: tuple[int, ...]) -> np.ndarray:
    field = f"{prefix}.{key}"
    if key not in d:
        raise KeyError(f"model field {field!r} is missing")
    try:
        arr = np.asarray(d[key], dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"model field {field!r} is not a numeric array: {err}") from err
    if arr.shape != shape:
        raise ValueError(f"model field {field!r} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"model field {field!r} has non-finite entries")
    return arr


def _scalar(d: Mapping[str, Any], key: str, prefix: str, lo: float, hi: float) -> float:
    field = f"{prefix}.{key}"
    if key not in d:
        raise KeyError(f"model field {field!r} is missing")
    value = d[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not lo <= value <= hi:
        raise ValueError(f"model field {field!r} must be a number in [{lo}, {hi}], got {value!r}")
    return float(value)


def _check_stochastic(field: str, arr: np.ndarray) -> None:
    if np.any(arr < 0) or not np.allclose(arr.sum(axis=-1), 1.0, atol=1e-9):
        raise ValueError(f"model field {field!r}: rows must be non-negative and sum to 1")


def _check_spd(field: str, cov: np.ndarray) -> None:
    if not np.allclose(cov, np.swapaxes(cov, -1, -2), atol=1e-12):
        raise ValueError(f"model field {field!r} must be symmetric")
    if np.any(np.linalg.eigvalsh(cov) <= 0):
        raise ValueError(f"model field {field!r} must be positive definite")


def model_from_dict(d: Mapping[str, Any], source: str = "<model>") -> ModelSpec:
    """Validates a parsed model file (see configs/models/paper.toml) into a `ModelSpec`; a bad
    or missing field is a ConfigError "source: model field '<field>' ...".

    Arrays are float64 numpy-backed jax arrays only if x64 is enabled; otherwise jax's default
    float. The numpy values are exactly those of the file.
    """
    try:
        return _model_from_dict(d)
    except (KeyError, ValueError, TypeError) as err:
        raise ConfigError(f"{source}: {err.args[0] if err.args else err}") from None


def _model_from_dict(d: Mapping[str, Any]) -> ModelSpec:
    if "model" not in d:
        raise KeyError("model field 'model' is missing")
    m = d["model"]
    states = tuple(m.get("states", ()))
    if not states or not all(isinstance(s, str) for s in states):
        raise ValueError(f"model field 'model.states' must be a list of names, got {states!r}")
    num_states = len(states)
    means = _array(m, "means", "model", (num_states, 3))
    obs_dim = means.shape[1]
    sigmas = _array(m, "sigmas", "model", (num_states, obs_dim, obs_dim))
    _check_spd("model.sigmas", sigmas)
    belief = _array(m, "initial_belief", "model", (NUM_DIRECTIONS, num_states))
    _check_stochastic("model.initial_belief", belief)
    if "transitions" not in m:
        raise KeyError("model field 'model.transitions' is missing")
    trans = m["transitions"]
    red, green = [], []
    for name in DIRECTION_NAMES:
        if name not in trans:
            raise KeyError(f"model field 'model.transitions.{name}' is missing")
        for key, out in (("red", red), ("green", green)):
            arr = _array(trans[name], key, f"model.transitions.{name}", (num_states, num_states))
            _check_stochastic(f"model.transitions.{name}.{key}", arr)
            out.append(arr)
    if "preference" not in m:
        raise KeyError("model field 'model.preference' is missing")
    pref = m["preference"]
    pref_mean = _array(pref, "mean", "model.preference", (obs_dim,))
    pref_cov = _array(pref, "cov", "model.preference", (obs_dim, obs_dim))
    _check_spd("model.preference.cov", pref_cov)
    if "policy" not in m:
        raise KeyError("model field 'model.policy' is missing")
    policy = m["policy"]
    gamma = _scalar(policy, "gamma", "model.policy", 0.0, 1.0)
    lam = _scalar(policy, "lambda", "model.policy", 0.0, math.inf)
    co2_scale = _scalar(m, "co2_scale", "model", 0.0, math.inf)
    default_horizon = policy.get("horizon", 500)
    _check_int("model.policy.horizon", default_horizon, 1)

    modes = d.get("modes", {})
    ref_d = dict(modes.get("aif_reference", {}))
    unknown = set(ref_d) - {f.name for f in dataclasses.fields(ReferenceSettings)}
    if unknown:
        raise ValueError(f"modes.aif_reference: unknown settings {sorted(unknown)}")
    ref_d.setdefault("horizon", default_horizon)
    paper_d = dict(modes.get("aif", {}))
    unknown = set(paper_d) - {f.name for f in dataclasses.fields(PaperSettings)}
    if unknown:
        raise ValueError(f"modes.aif: unknown settings {sorted(unknown)}")
    paper_d.setdefault("horizon", default_horizon)
    fit_d = d.get("fit", {})
    edges = fit_d.get("count_bin_edges", FitSettings.count_bin_edges)
    try:
        edges = tuple(float(e) for e in edges)
    except (TypeError, ValueError) as err:
        raise ValueError(f"fit.count_bin_edges must be numbers: {err}") from err
    if len(edges) != num_states + 1:
        raise ValueError(
            f"fit.count_bin_edges must have {num_states + 1} edges for {num_states} states, "
            f"got {len(edges)}"
        )

    model = TrafficModel(
        means=jnp.asarray(means),
        sigmas=jnp.asarray(sigmas),
        initial_belief=jnp.asarray(belief),
        t_red=jnp.asarray(np.stack(red)),
        t_green=jnp.asarray(np.stack(green)),
        pref_mean=jnp.asarray(pref_mean),
        pref_cov=jnp.asarray(pref_cov),
        gamma=jnp.asarray(gamma),
        lam=jnp.asarray(lam),
        co2_scale=jnp.asarray(co2_scale),
    )
    return ModelSpec(
        name=str(m.get("name", "unnamed")),
        states=states,
        model=model,
        reference=ReferenceSettings(**ref_d),
        paper=PaperSettings(**paper_d),
        fit=FitSettings(count_bin_edges=edges),
    )


def transitions(model: TrafficModel) -> Array:
    """(A, D, S, S): action a gives green to direction a and red to the other (SPEC 6.1)."""
    eye = jnp.eye(NUM_ACTIONS, NUM_DIRECTIONS, dtype=bool)  # [a, d] = (d has green under a)
    return jnp.where(eye[:, :, None, None], model.t_green[None], model.t_red[None])


def observation_matrix(model: TrafficModel, obs_count: Array, co2: Array, bus: Array) -> Array:
    """(D, O) model observation o_d = (n_d, co2_d * co2_scale, B_d) from per-direction inputs."""
    dtype = model.means.dtype
    return jnp.stack(
        [
            jnp.asarray(obs_count).astype(dtype),
            jnp.asarray(co2).astype(dtype) * model.co2_scale,
            jnp.asarray(bus).astype(dtype),
        ],
        axis=-1,
    )


def log_preference(model: TrafficModel) -> Array:
    """(S,) Eq. 7: log P(s_j) = -1/2 (d log 2pi + log|S*| + tr(S*^-1 S_j) + m_j^T S*^-1 m_j),
    m_j = mu* - mu_j: the expected log density of the preferred Gaussian under state j.

    The reference controller's copy: by inverse and slogdet, it differs from the core's Cholesky
    form (``aifjax.preference.gaussian_log_preference``, used by ``aif``) by an ulp, and keeps
    the reference's G bit for bit what was checked against the published traces."""
    inv = jnp.linalg.inv(model.pref_cov)
    _, log_det = jnp.linalg.slogdet(model.pref_cov)
    diff = model.pref_mean[None, :] - model.means  # (S, O)
    trace = jnp.einsum("ab,sba->s", inv, model.sigmas)
    maha = jnp.einsum("sa,ab,sb->s", diff, inv, diff)
    obs_dim = model.means.shape[-1]
    return -0.5 * (obs_dim * jnp.log(2.0 * jnp.pi) + log_det + trace + maha)


def controller_rollout(horizon: int, cycle: bool = True) -> RolloutConfig:
    """The AIF controllers' rollout structure, checked for a repeating carry (CYCLE_LAG,
    CYCLE_FROM) unless ``cycle`` is False (every step scored; performance only); the
    continuation's rule is ``aif_scoring.continuation``."""
    return RolloutConfig(
        horizon=horizon,
        unroll=4,
        cycle=CYCLE_LAG if cycle else 0,
        cycle_from=CYCLE_FROM,
    )


def core_model(model: TrafficModel) -> Model:
    """The TrafficModel as the core's factorised ``aifjax.Model``: one factor per direction, all
    sharing the Gaussian likelihood and the Eq. 7 preference; ``transitions[d, a]`` moves
    direction d under action a. Callable under jit (the core skips value checks on tracers)."""
    obs = gaussian_obs(model.means, model.sigmas)
    log_pref = gaussian_log_preference(obs, model.pref_mean, model.pref_cov)
    belief = jnp.asarray(model.initial_belief)
    return make_model(
        [obs] * belief.shape[0],
        jnp.swapaxes(transitions(model), 0, 1),
        jnp.broadcast_to(log_pref, belief.shape),
        belief,
    )
