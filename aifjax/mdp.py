"""Categorical POMDPs with several modalities and factor dependencies (pymdp 1.0's model class).

A modality m depends on the state factors ``a_deps[m]``: A_m (O_m, *S[a_deps[m]]), column
stochastic over its first axis. The transition of factor f depends on the state factors
``b_deps[f]`` and the control factors ``b_controls[f]``: B_f (*U[b_controls[f]], *S[b_deps[f]],
S_f), row = from (the last axis is the next state), so with b_deps = (f,) and one control factor
B_f[u] is the core's ``transitions[f, a]`` (b' = b @ B). pymdp's B_f (S_f, *S[deps], U_f) is
``np.moveaxis(B_f, (0, -1), (-1, 0))`` here (``from_pymdp``).

A ``DiscreteModel`` carries its ``Structure`` (sizes and dependencies) as static pytree data:
``jax.tree.map``, ``jit`` and ``vmap`` see only its arrays, and every function here takes the
model alone (``infer_states(model, prior, obs)``, as ``aifjax.infer_states``). The factorised
``aifjax.Model`` is the special case of one modality per factor, one-to-one dependencies and one
control factor shared by every factor (``from_model``).

Inference is pymdp's: exact Bayes for one factor, otherwise mean-field fixed-point iteration
(FPI) log q_f = log prior_f + sum_{m: f in a_deps[m]} E_{q_-f}[log A_m[o_m]], from flat beliefs,
``num_iter`` sweeps. Likelihood zeros are clipped at float64 machine epsilon inside logs (as
pymdp), so that mean-field messages stay finite. The EFE of a policy sums, over its K steps,
G_t = -(utility + state information gain + novelty) with utility = sum_m q(o_m) . C_m, the
exact information gain H[q(o_m)] - E_q[H[A_m]], and optionally the parameter information gain
of ``aifjax.learning`` (no discount, as pymdp). Learning, policy posterior and action selection
are ``aifjax.learning`` and ``aifjax.policy`` applied per modality and factor.

A modality may instead be Gaussian (a ``GaussianObs`` of one factor, means (S_f, O)): its
log-likelihood is the Gaussian density, its preference a per-state log preference (S_f,) (e.g.
``aifjax.gaussian_log_preference``), its information gain the pairwise-KL estimate of
``aifjax.epistemic``, and it learns by the NIW update (``Learned.p_a[m]`` an ``NIW``); outcomes
are then passed as a tuple, one entry per modality (an int index or an (O,) vector).
Variational free energy (mean field): F[q] = sum_f KL(q_f || prior_f) - sum_m E_q[log A_m[o_m]]
>= -log p(o) (``free_energy``, ``log_evidence``: exact, over the joint state space).
(One module: the model, its inference, planning and learning share the dependency bookkeeping.)

Shapes: F state factors, M modalities, C control factors, S_f, O_m, U_c their sizes, P policies,
K depth.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import xlogy

from aifjax.epistemic import gaussian_mi_table, kernel_mixture_mi
from aifjax.learning import NIW, dirichlet_mean, info_gain_weights, learn_gaussian, niw_expected_obs
from aifjax.observation import categorical_row, mvn_log_pdf
from aifjax.policy import enumerate_policies  # noqa: F401  (transitional: its former address)
from aifjax.reductions import small_softmax, small_sum
from aifjax.types import Array, CategoricalObs, EFETerms, GaussianObs, Model

_TINY = float(np.finfo(np.float64).eps)
Deps = tuple[tuple[int, ...], ...]


@jax.tree_util.register_static
@dataclass(frozen=True)
class Structure:
    """Sizes and dependencies of a ``DiscreteModel`` (static: hashable, a pytree without leaves,
    so it may be passed to a jitted function or held in a model)."""

    num_states: tuple[int, ...]  # S_f
    num_obs: tuple[int, ...]  # O_m
    num_controls: tuple[int, ...]  # U_c
    a_deps: Deps  # state factors of each modality
    b_deps: Deps  # state factors each factor's transition depends on
    b_controls: Deps  # control factors each factor's transition depends on
    # lowering of the small contractions (performance only, as ``aifjax.efe.Contraction``):
    # "fused" for unbatched calls on CPU, "dot" once vmapped over many agents
    contract: str = "fused"


class DiscreteModel(NamedTuple):
    """A categorical POMDP: arrays (tuples over modalities / factors) and its static structure.

    Build with ``make_discrete_model`` or ``from_pymdp`` (validate); see the module doc.
    """

    likelihoods: tuple[Array | GaussianObs, ...]  # A_m (O_m, *S[a_deps[m]])
    transitions: tuple[Array, ...]  # B_f (*U[b_controls[f]], *S[b_deps[f]], S_f), row = from
    log_c: tuple[Array, ...]  # (O_m,) log preference over outcomes (pymdp's C)
    initial: tuple[Array, ...]  # (S_f,) D
    structure: Structure  # static: no leaves


def _model_first(fn):
    """Transitional: also accept the former leading ``Structure`` argument, which then replaces
    the model's own (``f(st, model, ...)`` is ``f(model._replace(structure=st), ...)``)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if args and isinstance(args[0], Structure):
            st, model, *rest = args
            return fn(model._replace(structure=st), *rest, **kwargs)
        return fn(*args, **kwargs)

    return wrapper


def _deps(given: Sequence[Sequence[int]] | None, n: int, name: str, bound: int) -> Deps:
    out = tuple((i,) for i in range(n)) if given is None else tuple(tuple(d) for d in given)
    if len(out) != n or any(not d or min(d) < 0 or max(d) >= bound for d in out):
        raise ValueError(f"{name} must list {n} non-empty index tuples in [0, {bound}), got {out}")
    return out


def make_discrete_model(
    likelihoods: Sequence[Array],
    transitions: Sequence[Array],
    log_c: Sequence[Array] | None = None,
    initial: Sequence[Array] | None = None,
    *,
    a_deps: Sequence[Sequence[int]] | None = None,
    b_deps: Sequence[Sequence[int]] | None = None,
    b_controls: Sequence[Sequence[int]] | None = None,
    contract: str = "fused",
) -> DiscreteModel:
    """Validate and assemble a categorical POMDP; dependencies default to one-to-one.

    log_c defaults to zeros (no preference), initial to flat beliefs. ``contract``: see
    ``Structure.contract`` (performance only).

    Raises:
      ValueError: naming the field (``likelihoods[m]``, ``transitions[f]``, ...) whose shape or
        values are wrong.
    """
    f_n = len(transitions)
    b_deps = _deps(b_deps, f_n, "b_deps", f_n)
    ctrl = _deps(b_controls, f_n, "b_controls", f_n if b_controls is None else 10**9)
    s = []
    for f, b in enumerate(transitions):
        nd = len(ctrl[f]) + len(b_deps[f]) + 1
        if np.ndim(b) != nd:
            raise ValueError(
                f"transitions[{f}] must have {nd} axes (U..., S..., S_f), got shape {np.shape(b)}"
            )
        s.append(np.shape(b)[-1])
    num_states = tuple(s)
    n_c = max(max(c) for c in ctrl) + 1
    u = [0] * n_c
    for f, b in enumerate(transitions):
        want_s = tuple(num_states[d] for d in b_deps[f])
        if tuple(np.shape(b)[len(ctrl[f]) : -1]) != want_s:
            raise ValueError(
                f"transitions[{f}] state axes must be {want_s} (b_deps {b_deps[f]}),"
                f" got shape {np.shape(b)}"
            )
        for k, c in enumerate(ctrl[f]):
            if u[c] not in (0, np.shape(b)[k]):
                raise ValueError(
                    f"transitions[{f}] gives control factor {c} {np.shape(b)[k]} "
                    f"actions, another factor {u[c]}"
                )
            u[c] = np.shape(b)[k]
        _check_stochastic(f"transitions[{f}]", b, -1)
    a_deps = _deps(a_deps, len(likelihoods), "a_deps", f_n)
    for m, a in enumerate(likelihoods):
        want = tuple(num_states[d] for d in a_deps[m])
        if isinstance(a, GaussianObs):
            if len(want) != 1 or np.shape(a.means)[0] != want[0]:
                raise ValueError(
                    f"likelihoods[{m}] (Gaussian) must depend on one factor and have means "
                    f"(S_f, O), got a_deps {a_deps[m]} and means {np.shape(a.means)}"
                )
            continue
        if np.ndim(a) != 1 + len(want) or tuple(np.shape(a)[1:]) != want:
            raise ValueError(
                f"likelihoods[{m}] must have shape (O_m, *{want}) (a_deps "
                f"{a_deps[m]}), got shape {np.shape(a)}"
            )
        _check_stochastic(f"likelihoods[{m}]", a, 0)
    num_obs = tuple(int(np.shape(_first(a))[-1 if _gauss(a) else 0]) for a in likelihoods)
    dtype = jnp.asarray(_first(likelihoods[0])).dtype
    # a Gaussian modality's preference is per state of its factor (e.g. gaussian_log_preference)
    pref_sizes = [
        num_states[a_deps[m][0]] if _gauss(a) else num_obs[m] for m, a in enumerate(likelihoods)
    ]
    if log_c is None:
        log_c = [np.zeros(o) for o in pref_sizes]
    if initial is None:
        initial = [np.full(n, 1.0 / n) for n in num_states]
    for name, xs, sizes in (("log_c", log_c, pref_sizes), ("initial", initial, num_states)):
        if len(xs) != len(sizes):
            raise ValueError(f"{name} must hold {len(sizes)} arrays, got {len(xs)}")
        for i, (x, n) in enumerate(zip(xs, sizes, strict=True)):
            if np.shape(x) != (n,):
                raise ValueError(f"{name}[{i}] must have shape ({n},), got shape {np.shape(x)}")
    for f, d in enumerate(initial):
        _check_stochastic(f"initial[{f}]", d, 0)
    if contract not in ("fused", "dot"):
        raise ValueError(f"contract must be 'fused' or 'dot', got {contract!r}")
    structure = Structure(num_states, num_obs, tuple(u), a_deps, b_deps, ctrl, contract)
    cast = lambda xs: tuple(jnp.asarray(x, dtype) for x in xs)  # noqa: E731
    return DiscreteModel(
        tuple(a if _gauss(a) else jnp.asarray(a, dtype) for a in likelihoods),
        cast(transitions),
        cast(log_c),
        cast(initial),
        structure,
    )


def _check_stochastic(name: str, x: Array, axis: int) -> None:
    if isinstance(x, jax.core.Tracer):
        return
    a = np.asarray(x)
    if not np.issubdtype(a.dtype, np.floating):
        raise ValueError(f"{name} must be a floating-point array, got dtype {a.dtype}")
    atol = 1e-4 if a.dtype == np.float32 else 1e-8
    if np.any(a < 0) or not np.allclose(a.sum(axis=axis), 1.0, atol=atol, rtol=0):
        raise ValueError(
            f"{name} (shape {a.shape}) must be nonnegative and sum to 1 along axis {axis}"
        )


def from_pymdp(A, B, C=None, D=None, A_dependencies=None, B_dependencies=None) -> DiscreteModel:
    """A model from pymdp arrays: A_m (O_m, *S[A_dependencies[m]]), pymdp's B layout B_f
    (S_f next, *S[B_dependencies[f]] previous, U_f action), columns summing to 1 over axis 0,
    one control factor per factor; C, D as pymdp (lists of (O_m,), (S_f,)).

    Raises:
      ValueError: naming the array, with a hint when it has pymdp 1.0's leading batch axis
        (pass ``B[f][0]``) or looks like (previous, next, action) (``np.swapaxes(B[f], 0, 1)``).
    """
    n_f = len(B)
    b_deps = _deps(B_dependencies, n_f, "B_dependencies", n_f)
    a_deps = [(m,) for m in range(len(A))] if A_dependencies is None else A_dependencies
    for name, xs, lead, all_deps in (("A", A, 1, a_deps), ("B", B, 2, b_deps)):
        for i, x in enumerate(xs):
            want = lead + len(all_deps[i])
            if np.ndim(x) == want + 1 and np.shape(x)[0] == 1:
                raise ValueError(
                    f"{name}[{i}] has shape {np.shape(x)}: a leading batch axis (pymdp 1.0 agents "
                    f"batch their arrays); pass {name}[{i}][0] (one agent's array)"
                )
            if np.ndim(x) != want:
                raise ValueError(
                    f"{name}[{i}] must have {want} axes in pymdp's layout, got shape {np.shape(x)}"
                )
    for f, b in enumerate(B):
        b = np.asarray(b)
        if np.issubdtype(b.dtype, np.floating) and not np.allclose(b.sum(axis=0), 1.0, atol=1e-4):
            hint = (
                f"; it sums to 1 over axis 1: it looks like (previous, next, action), pass "
                f"np.swapaxes(B[{f}], 0, 1)"
                if b.ndim >= 3 and np.allclose(b.sum(axis=1), 1.0, atol=1e-4)
                else ""
            )
            raise ValueError(
                f"B[{f}] (shape {b.shape}) must be pymdp's (next, *previous, action) with columns "
                f"summing to 1 over axis 0 (the next state){hint}"
            )
    trans = [np.moveaxis(np.asarray(b), (0, -1), (-1, 0)) for b in B]
    return make_discrete_model(
        [np.asarray(a) for a in A], trans, C, D, a_deps=A_dependencies, b_deps=B_dependencies
    )


def from_model(model: Model, contract: str = "fused") -> DiscreteModel:
    """The factorised ``Model`` as a ``DiscreteModel``: factor f observed by modality f alone,
    its transitions driven by one control factor (the joint action) shared by all factors.

    A categorical factor keeps its per-state preference as an outcome preference only where
    that is exact: log_c is solved for (least squares) and checked to reproduce
    ``model.log_preference``; otherwise a ``ValueError`` names the factor. A Gaussian factor's
    preference is per state already.
    """
    n_f = model.transitions.shape[0]
    obs = [jax.tree.map(lambda x, f=f: x[f], model.obs) for f in range(n_f)]
    if isinstance(model.obs, CategoricalObs):
        log_c = []
        for f, o in enumerate(obs):
            a = np.asarray(o.matrix)
            lp = np.asarray(model.log_preference[f])
            c, *_ = np.linalg.lstsq(a.T, lp, rcond=None)
            if not np.allclose(a.T @ c, lp, atol=1e-8):
                raise ValueError(
                    f"log_preference[{f}] is no outcome preference A^T log_c: use Gaussian "
                    "factors or build the DiscreteModel with make_discrete_model"
                )
            log_c.append(c)
        likelihoods = [o.matrix for o in obs]
    else:
        log_c = list(model.log_preference)
        likelihoods = obs
    return make_discrete_model(
        likelihoods,
        [model.transitions[f] for f in range(n_f)],
        log_c,
        list(model.initial),
        b_controls=[(0,)] * n_f,
        contract=contract,
    )


def _dot(t: Array, vecs: dict[int, Array], how: str = "fused") -> Array:
    """Contract the axes ``vecs`` keys of ``t`` with the vectors; the others stay, in order."""
    if how == "dot":
        letters = "abcdefghijklmnopqrstuvwxyz"[: t.ndim]
        ins = ",".join([letters] + [letters[i] for i in vecs])
        out = "".join(c for i, c in enumerate(letters) if i not in vecs)
        return jnp.einsum(f"{ins}->{out}", t, *vecs.values())
    # a broadcast product and a sum, not a dot: these tensors are tiny, and XLA fuses the
    # reduction with the element-wise work around it (fewer kernels per step on CPU)
    for i, v in vecs.items():
        shape = [1] * t.ndim
        shape[i] = v.shape[0]
        t = t * v.reshape(shape)
    return small_sum(t, tuple(vecs)) if vecs else t


def _gauss(a: object) -> bool:
    return isinstance(a, GaussianObs)


def _first(a: Array | GaussianObs) -> Array:
    return a.means if _gauss(a) else a


def _modality_log_lik(a: Array | GaussianObs, o: Array) -> Array:
    if _gauss(a):
        return mvn_log_pdf(a, jnp.asarray(o, a.means.dtype))
    # an outcome out of range: ValueError when concrete, NaN under jit (never clamped)
    return _log(categorical_row(a, o))


def _log(x: Array) -> Array:
    return jnp.log(jnp.clip(x, _TINY))


def _log_liks(model: DiscreteModel, obs) -> list[Array]:
    st = model.structure
    m = len(st.num_obs)
    if isinstance(obs, (list, tuple)):
        ok = len(obs) == m
    else:
        ok = np.ndim(obs) == 1 and np.shape(obs)[0] == m
    if not ok:
        got = f"{len(obs)} entries" if isinstance(obs, (list, tuple)) else f"shape {np.shape(obs)}"
        raise ValueError(f"obs must hold one outcome per modality, (M,) = ({m},), got {got}")
    return [_modality_log_lik(a, o) for a, o in zip(model.likelihoods, obs, strict=True)]


@_model_first
def infer_states(
    model: DiscreteModel, prior: Sequence[Array], obs: Array, num_iter: int = 16
) -> tuple[Array, ...]:
    """Posterior q(s_f) of every factor given its prior and one outcome per modality (M,) int
    (a tuple with (O,) vectors for Gaussian modalities)."""
    st = model.structure
    if len(prior) != len(st.num_states):
        raise ValueError(f"prior must hold {len(st.num_states)} arrays (S_f,), got {len(prior)}")
    lls = _log_liks(model, obs)
    log_prior = [_log(p) for p in prior]
    if len(prior) == 1 or all(len(d) == 1 for d in st.a_deps):
        # every modality sees one factor: the messages do not depend on q, so FPI's first sweep
        # is its fixed point (pymdp iterates regardless, to the same result)
        msgs = [jnp.zeros_like(x) for x in log_prior]
        for ll, (f,) in zip(lls, st.a_deps, strict=True):
            msgs[f] = msgs[f] + ll
        return tuple(small_softmax(m + lp) for m, lp in zip(msgs, log_prior, strict=True))

    def sweep(log_q, _):
        q = [small_softmax(x) for x in log_q]
        msgs = [jnp.zeros_like(x) for x in log_prior]
        for ll, deps in zip(lls, st.a_deps, strict=True):
            for k, f in enumerate(deps):
                others = {j: q[d] for j, d in enumerate(deps) if j != k}
                msgs[f] = msgs[f] + _dot(ll, others, st.contract)
        return [m + lp for m, lp in zip(msgs, log_prior, strict=True)], None

    log_q, _ = jax.lax.scan(sweep, [jnp.zeros_like(x) for x in log_prior], None, length=num_iter)
    return tuple(small_softmax(x) for x in log_q)


def _transition(st: Structure, b: Array, f: int, action: Array) -> Array:
    return b[tuple(action[c] for c in st.b_controls[f])]


def _joint_log_prior(prior: Sequence[Array]) -> Array:
    # log prod_f prior_f(s_f) over the joint state space, (*S)
    out = jnp.zeros((), prior[0].dtype)
    for f, p in enumerate(prior):
        shape = [1] * len(prior)
        shape[f] = p.shape[0]
        out = out + _log(p).reshape(shape)
    return out


def _joint_log_lik(model: DiscreteModel, lls: list[Array]) -> Array:
    # sum_m log A_m[o_m] broadcast over the joint state space, (*S)
    st = model.structure
    out = jnp.zeros(st.num_states, lls[0].dtype)
    for ll, deps in zip(lls, st.a_deps, strict=True):
        order = sorted(range(len(deps)), key=lambda k: deps[k])
        shape = [1] * len(st.num_states)
        for d in deps:
            shape[d] = st.num_states[d]
        out = out + jnp.transpose(ll, order).reshape(shape)
    return out


@_model_first
def log_evidence(model: DiscreteModel, prior: Sequence[Array], obs) -> Array:
    """log p(o) = log sum_s prod_f prior_f(s_f) prod_m A_m[o_m, s], shape (), exactly over the
    joint state space (prod S_f states: for models of moderate size); zeros clipped at machine
    epsilon inside logs, as ``infer_states``."""
    lls = _log_liks(model, obs)
    joint = _joint_log_prior(prior) + _joint_log_lik(model, lls)
    return jax.scipy.special.logsumexp(joint)


@_model_first
def free_energy(model: DiscreteModel, qs: Sequence[Array], prior: Sequence[Array], obs) -> Array:
    """Mean-field variational free energy F = sum_f KL(q_f || prior_f) - E_q[sum_m log A_m[o_m]],
    shape (); >= -log_evidence, equal when q is the exact (factorised) posterior. Zeros of the
    prior and the likelihoods are clipped at machine epsilon inside logs, as ``infer_states``."""
    st = model.structure
    lls = _log_liks(model, obs)
    kl = 0.0
    for q, p in zip(qs, prior, strict=True):
        pos = q > 0
        kl = kl + jnp.sum(jnp.where(pos, q * (jnp.log(jnp.where(pos, q, 1.0)) - _log(p)), 0.0))
    acc = 0.0
    for ll, deps in zip(lls, st.a_deps, strict=True):
        acc = acc + _dot(ll, {k: qs[d] for k, d in enumerate(deps)}, "dot")
    return kl - acc


@_model_first
def predict(model: DiscreteModel, qs: Sequence[Array], action: Array) -> tuple[Array, ...]:
    """Next-state marginals sum_s B_f[u](s_deps, s') prod q(s_deps), action (C,) int."""
    st = model.structure
    return tuple(
        _dot(
            _transition(st, b, f, action),
            {k: qs[d] for k, d in enumerate(st.b_deps[f])},
            st.contract,
        )
        for f, b in enumerate(model.transitions)
    )


@_model_first
def expected_obs(model: DiscreteModel, qs: Sequence[Array]) -> tuple[Array, ...]:
    """Predicted outcome distributions q(o_m) (O_m,) under factorised beliefs (Gaussian: mean)."""
    st = model.structure
    return tuple(
        a.means.T @ qs[deps[0]]  # a Gaussian modality: the predicted mean (O,)
        if _gauss(a)
        else _dot(a, {k + 1: qs[d] for k, d in enumerate(deps)}, st.contract)
        for a, deps in zip(model.likelihoods, st.a_deps, strict=True)
    )


class Learned(NamedTuple):
    """Parameters being learned; None where a modality / factor is not learned."""

    p_a: tuple[Array | NIW | None, ...]  # Dirichlet like likelihoods; NIW for a Gaussian one
    p_b: tuple[Array | None, ...]  # like transitions


@_model_first
def step_terms(
    model: DiscreteModel,
    qs: Sequence[Array],
    action: Array,
    learned: Learned | None = None,
) -> tuple[tuple[Array, ...], Array, Array, Array]:
    """One policy step from beliefs qs: (next beliefs, utility, info gain, novelty)."""
    st = model.structure
    nxt = predict(model, qs, action)
    qo = expected_obs(model, nxt)
    util, info = 0.0, 0.0
    for o, a, c, deps in zip(qo, model.likelihoods, model.log_c, st.a_deps, strict=True):
        if _gauss(a):  # utility per state, the pairwise-KL estimate of the information gain
            util = util + jnp.dot(nxt[deps[0]], c)
            info = info + kernel_mixture_mi(nxt[deps[0]], gaussian_mi_table(a).kernel)
            continue
        util = util + small_sum(o * c, 0)
        h_a = -small_sum(xlogy(a, jnp.clip(a, _TINY)), 0)
        info = (
            info
            - small_sum(xlogy(o, jnp.clip(o, _TINY)), 0)
            - _dot(h_a, dict(enumerate([nxt[d] for d in deps])), st.contract)
        )
    nov = jnp.zeros((), util.dtype)
    if learned is not None:
        for o, p, deps in zip(qo, learned.p_a, st.a_deps, strict=True):
            if p is not None and not isinstance(p, NIW):  # NIW novelty: not modelled
                w = info_gain_weights(p, 0)
                nov = nov + o @ _dot(w, {k + 1: nxt[d] for k, d in enumerate(deps)}, st.contract)
        for f, p in enumerate(learned.p_b):
            if p is not None:
                w = info_gain_weights(_transition(st, p, f, action), -1)
                nov = nov + nxt[f] @ _dot(
                    w, {k: qs[d] for k, d in enumerate(st.b_deps[f])}, st.contract
                )
    return nxt, util, info, nov


@_model_first
def policy_efe(
    model: DiscreteModel,
    qs: Sequence[Array],
    policy: Array,
    learned: Learned | None = None,
    *,
    use_utility: bool = True,
    use_info_gain: bool = True,
) -> EFETerms:
    """EFE terms of one policy (K, C), summed over its K steps (pymdp's compute_neg_efe_policy);
    G = -(utility + info_gain + novelty), novelty zero unless ``learned`` is given."""

    # K is small and static: an unrolled loop lets XLA fuse the steps (a scan would not)
    # three sums, not a stack: XLA fuses a stack of reductions into one slow loop
    q, u, i, n = tuple(qs), 0.0, 0.0, 0.0
    for a in jnp.asarray(policy, jnp.int32):
        # the barrier materialises each step's terms once: fused on, XLA would recompute the
        # whole step inside every consumer of them (G, each term, the next step)
        q, du, di, dn = jax.lax.optimization_barrier(step_terms(model, q, a, learned))
        u = u + du if use_utility else u + jnp.zeros_like(du)
        i = i + di if use_info_gain else i + jnp.zeros_like(di)
        n = n + dn
    return EFETerms(utility=u, info_gain=i, g=-(u + i + n), novelty=n)


@_model_first
def all_policies_efe(
    model: DiscreteModel,
    qs: Sequence[Array],
    policies: Array,
    learned: Learned | None = None,
    **flags: bool,
) -> EFETerms:
    """``policy_efe`` of every policy (P, K, C): (P,) leaves."""
    st = model.structure
    if np.ndim(policies) != 3 or np.shape(policies)[2] != len(st.num_controls):
        raise ValueError(
            f"policies must have shape (P, K, C = {len(st.num_controls)}), got "
            f"shape {np.shape(policies)}"
        )
    return jax.vmap(lambda p: policy_efe(model, qs, p, learned, **flags))(
        jnp.asarray(policies, jnp.int32)
    )


def learned_model(model: DiscreteModel, learned: Learned) -> DiscreteModel:
    """The model with every learned likelihood / transition replaced by its Dirichlet mean."""
    a = tuple(
        x if p is None else niw_expected_obs(p) if isinstance(p, NIW) else dirichlet_mean(p, 0)
        for x, p in zip(model.likelihoods, learned.p_a, strict=True)
    )
    b = tuple(
        x if p is None else dirichlet_mean(p, -1)
        for x, p in zip(model.transitions, learned.p_b, strict=True)
    )
    return model._replace(likelihoods=a, transitions=b)


@_model_first
def learn(
    model: DiscreteModel,
    learned: Learned,
    obs: Array,
    qs: Sequence[Array],
    prev: Sequence[Array] | None = None,
    action: Array | None = None,
    *,
    lr_a: float | Array = 1.0,
    lr_b: float | Array = 1.0,
    forget: float | Array = 1.0,
) -> Learned:
    """One Dirichlet step: p_A_m += o_m (x) q(s_deps); p_B_f += [u] (x) q_prev(s_deps) (x) q(s_f).

    ``prev``/``action`` (C,) are the posterior and action of the previous step (None, or an
    action of -1, at the first step: transitions learn nothing). Old counts are scaled by
    ``forget`` (omega in (0, 1]) first. Only ``model.structure`` is read.
    """
    st = model.structure
    p_a = []
    for m, p in enumerate(learned.p_a):
        if p is None:
            p_a.append(None)
            continue
        if isinstance(p, NIW):
            q = qs[st.a_deps[m][0]]
            p_a.append(learn_gaussian(p, obs[m], q, lr=lr_a, forget=forget))
            continue
        o = jax.nn.one_hot(obs[m], st.num_obs[m], dtype=p.dtype)
        counts = _outer([o] + [qs[d] for d in st.a_deps[m]])
        p_a.append(forget * p + lr_a * counts)
    p_b = []
    for f, p in enumerate(learned.p_b):
        if p is None or prev is None:
            p_b.append(p)
            continue
        hots = [
            jax.nn.one_hot(action[c], st.num_controls[c], dtype=p.dtype) for c in st.b_controls[f]
        ]
        counts = _outer(hots + [prev[d] for d in st.b_deps[f]] + [qs[f]])
        p_b.append(forget * p + lr_b * counts)
    return Learned(tuple(p_a), tuple(p_b))


def _outer(vs: list[Array]) -> Array:
    out = vs[0]
    for v in vs[1:]:
        out = jnp.multiply.outer(out, v)
    return out
