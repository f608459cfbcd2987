"""aifjax.mcts: the mctx search over beliefs; key determinism, vmap, the obvious best action."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("mctx")

from aifjax import mdp
from aifjax.mcts import MCTSConfig, mcts_search


def _pair(out):
    return (out.structure, out) if hasattr(out, "structure") else tuple(out)


def test_search__finds_the_preferred_state_and_repeats_with_its_key():
    # two states, observed exactly; action 1 moves to state 1, the preferred outcome
    st, model = _pair(
        mdp.make_discrete_model(
            [np.eye(2)], [np.stack([np.eye(2), np.eye(2)[[1, 1]]])], log_c=[np.array([0.0, 3.0])]
        )
    )
    cfg = MCTSConfig(num_simulations=16, max_depth=3)
    search = jax.jit(lambda k, q: mcts_search(k, st, model, q, cfg))
    q0 = (jnp.array([1.0, 0.0]),)
    a = search(jax.random.key(0), q0)
    b = search(jax.random.key(0), q0)
    assert int(a.action) == 1 and float(a.q_pi[1]) > 0.5
    np.testing.assert_array_equal(a.q_pi, b.q_pi)
    batch = jax.jit(jax.vmap(lambda k, q: mcts_search(k, st, model, (q,), cfg)))(
        jax.random.split(jax.random.key(0), 2), jnp.array([[1.0, 0.0], [1.0, 0.0]])
    )
    assert batch.q_pi.shape == (2, 2) and np.all(np.asarray(batch.action) == 1)
    with pytest.raises(ValueError, match="algorithm"):
        MCTSConfig(algorithm="alphazero")
