"""Environments in the gymnax style for the agent-environment loop (``aifjax.loop``).

An ``Env`` is a pair of pure functions with the parameters as a pytree argument (so a batch of
worlds is a ``vmap`` over them):

  reset(key, params) -> (obs, state)
  step(key, state, action, params) -> (obs, state)

As pymdp 1.0's ``Env`` (``pymdp.envs.env``), and unlike gymnax, there is no reward or done flag:
an active-inference agent's goal is its preference over outcomes. Two generic generative
processes: ``discrete_env`` samples a categorical POMDP (``aifjax.mdp``, params a
``DiscreteModel``: its likelihoods, transitions and initial states; key use as pymdp's
``PymdpEnv``, so the same key gives the same draws), and ``model_env`` a factorised ``Model``
(Gaussian or categorical observations, one joint action). ``tmaze`` and ``grid_world`` build
pymdp's ``TMaze`` and ``GridWorld`` as categorical POMDPs (``make_discrete_model``'s result
for their arrays).

Shapes: F factors, M modalities, C control factors, S states, O outcomes or dimensions.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aifjax import mdp
from aifjax.types import Array, GaussianObs, Model


class Env(NamedTuple):
    reset: Callable[[Array, Any], tuple[Array, Any]]
    step: Callable[[Array, Any, Array, Any], tuple[Array, Any]]


def _draw(key: Array, p: Array) -> Array:
    # jax.random.choice's inverse-CDF draw, as pymdp's cat_sample (the same key, the same index)
    return jax.random.choice(key, p.shape[-1], p=p).astype(jnp.int32)


def discrete_env(structure: mdp.Structure | mdp.DiscreteModel) -> Env:
    """A categorical POMDP as an environment; params: the ``DiscreteModel`` of the process.

    ``structure``: its sizes and dependencies (or a model carrying them). state: (F,) int32
    hidden states; obs: (M,) int32 outcomes; action: (C,) int control states.
    """
    st = getattr(structure, "structure", structure)
    if not isinstance(st, mdp.Structure):
        raise ValueError(f"structure must be an aifjax.mdp.Structure, got {type(st).__name__}")

    def sample_obs(key: Array, state: Array, params: mdp.DiscreteModel) -> Array:
        keys = jax.random.split(key, len(st.num_obs))
        return jnp.stack(
            [
                _draw(keys[m], a[(slice(None), *(state[d] for d in deps))])
                for m, (a, deps) in enumerate(zip(params.likelihoods, st.a_deps, strict=True))
            ]
        )

    def reset(key: Array, params: mdp.DiscreteModel) -> tuple[Array, Array]:
        keys = jax.random.split(key, len(st.num_states) + 1)
        state = jnp.stack([_draw(keys[1 + f], d) for f, d in enumerate(params.initial)])
        return sample_obs(keys[0], state, params), state

    def step(
        key: Array, state: Array, action: Array, params: mdp.DiscreteModel
    ) -> tuple[Array, Array]:
        if np.shape(action) != (len(st.num_controls),):
            raise ValueError(
                f"action must have shape (C,) = ({len(st.num_controls)},), got {np.shape(action)}"
            )
        key_state, key_obs = jax.random.split(key)
        keys = jax.random.split(key_state, len(st.num_states))
        nxt = []
        for f, b in enumerate(params.transitions):
            index = tuple(action[c] for c in st.b_controls[f]) + tuple(
                state[d] for d in st.b_deps[f]
            )
            nxt.append(_draw(keys[f], b[index]))
        state = jnp.stack(nxt)
        return sample_obs(key_obs, state, params), state

    return Env(reset=reset, step=step)


def model_env() -> Env:
    """A factorised ``Model`` as an environment; params: the ``Model`` of the process.

    state: (F,) int32 hidden states; action: () int joint action; obs: (F, O) Gaussian draws
    N(means[f, s_f], covs[f, s_f]) or (F,) int32 categorical outcomes.
    """

    def sample_obs(key: Array, state: Array, params: Model) -> Array:
        keys = jax.random.split(key, state.shape[0])
        if isinstance(params.obs, GaussianObs):

            def one(k, means, covs, s):
                z = jax.random.normal(k, means.shape[-1:], means.dtype)
                return means[s] + jnp.linalg.cholesky(covs[s]) @ z

            return jax.vmap(one)(keys, params.obs.means, params.obs.covs, state)
        return jax.vmap(lambda k, m, s: _draw(k, m[:, s]))(keys, params.obs.matrix, state)

    def reset(key: Array, params: Model) -> tuple[Array, Array]:
        k_state, k_obs = jax.random.split(key)
        keys = jax.random.split(k_state, params.initial.shape[0])
        state = jax.vmap(_draw)(keys, params.initial)
        return sample_obs(k_obs, state, params), state

    def step(key: Array, state: Array, action: Array, params: Model) -> tuple[Array, Array]:
        if np.ndim(action) != 0:
            raise ValueError(f"action must be a joint action (), got shape {np.shape(action)}")
        k_state, k_obs = jax.random.split(key)
        keys = jax.random.split(k_state, state.shape[0])
        rows = jax.vmap(lambda b, s: b[action, s])(params.transitions, state)  # (F, S)
        state = jax.vmap(_draw)(keys, rows)
        return sample_obs(k_obs, state, params), state

    return Env(reset=reset, step=step)


_CENTRE, _LEFT, _RIGHT, _CUE, _MIDDLE = range(5)


def tmaze(
    cue_validity: float = 0.95,
    reward_probability: float = 1.0,
    punishment_probability: float = 1.0,
    reward_condition: int | None = None,
) -> mdp.DiscreteModel:
    """pymdp's ``TMaze``: locations (centre, left, right, cue, middle) and the reward's side.

    Modalities: location (identity), reward (none, reward, punishment; in the arm of the reward
    condition with ``reward_probability``, in the other with ``punishment_probability``), cue
    (none, left, right; at the cue location, right with ``cue_validity``). A move goes to the
    action's location when adjacent (centre-cue, centre-middle, middle-left, middle-right),
    otherwise stays. The reward condition is fixed (``reward_condition``) or 50/50.
    """
    a_loc = np.eye(5)
    a_rew = np.zeros((3, 5, 2))
    a_cue = np.zeros((3, 5, 2))
    for c in range(2):
        for loc in (_CENTRE, _MIDDLE, _CUE):
            a_rew[0, loc, c] = 1.0
        for loc in (_CENTRE, _MIDDLE, _LEFT, _RIGHT):
            a_cue[0, loc, c] = 1.0
        a_cue[c + 1, _CUE, c] = cue_validity
        a_cue[2 - c, _CUE, c] = 1.0 - cue_validity
        for loc in (_LEFT, _RIGHT):
            if loc == c + 1:
                a_rew[1, loc, c], a_rew[0, loc, c] = reward_probability, 1 - reward_probability
            else:
                a_rew[2, loc, c], a_rew[0, loc, c] = (
                    punishment_probability,
                    1 - punishment_probability,
                )
    edges = {(0, 3), (3, 0), (0, 4), (4, 0), (4, 1), (1, 4), (4, 2), (2, 4)}
    b_loc = np.zeros((5, 5, 5))  # (action, from, to)
    for frm in range(5):
        for act in range(5):
            b_loc[act, frm, act if (frm, act) in edges else frm] = 1.0
    d_loc = np.eye(5)[_CENTRE]
    d_rew = np.full(2, 0.5) if reward_condition is None else np.eye(2)[int(reward_condition)]
    return mdp.make_discrete_model(
        [a_loc, a_rew, a_cue],
        [b_loc, np.eye(2)[None]],
        initial=[d_loc, d_rew],
        a_deps=[(0,), (0, 1), (0, 1)],
    )


def grid_world(
    shape: tuple[int, int] = (3, 3),
    initial_position: tuple[int, int] | None = None,
    walls: Iterable[tuple[int, int]] = (),
    include_stay: bool = True,
    success_prob: float = 1.0,
) -> mdp.DiscreteModel:
    """pymdp's ``GridWorld``: one location factor (row-major cells), observed exactly.

    Actions up, right, down, left (and stay): a move succeeds with ``success_prob`` and otherwise
    stays; a move off the grid or into a wall stays. D is one-hot at ``initial_position``, or
    uniform over the free cells.
    """
    rows, cols = shape
    if rows < 1 or cols < 1 or not 0.0 <= success_prob <= 1.0:
        raise ValueError(
            f"shape must be positive and success_prob in [0, 1], got {shape}, {success_prob}"
        )
    n = rows * cols
    blocked = {r * cols + c for r, c in walls if 0 <= r < rows and 0 <= c < cols}
    n_act = 4 + int(include_stay)
    b = np.zeros((n_act, n, n))  # (action, from, to)
    for s in range(n):
        r, c = divmod(s, cols)
        for act, (dr, dc) in enumerate(((-1, 0), (0, 1), (1, 0), (0, -1))):
            rr, cc = r + dr, c + dc
            target = rr * cols + cc if 0 <= rr < rows and 0 <= cc < cols else s
            target = s if target in blocked else target
            if target == s:
                b[act, s, s] = 1.0
            else:
                b[act, s, target] = success_prob
                b[act, s, s] = 1.0 - success_prob
        if include_stay:
            b[4, s, s] = 1.0
    if initial_position is None:
        d = np.array([0.0 if s in blocked else 1.0 for s in range(n)])
        d = d / d.sum() if d.sum() > 0 else np.full(n, 1.0 / n)
    else:
        start = initial_position[0] * cols + initial_position[1]
        if start in blocked:
            raise ValueError(f"initial_position {initial_position} is a wall")
        d = np.eye(n)[start]
    return mdp.make_discrete_model([np.eye(n)], [b], initial=[d])
