"""aifjax.inductive: reachability and inductive value against numpy; its use in G; errors."""

import jax.numpy as jnp
import numpy as np
import pytest

from aifjax import mdp
from aifjax.inductive import all_policies_inductive_value, inductive_value, reachability


def _pair(out):
    return (out.structure, out) if hasattr(out, "structure") else tuple(out)


def _line(n=4):
    """A line of n states, actions stay / right: the goal (the last state) is n-1 steps away."""
    stay, right = np.eye(n), np.eye(n, k=1)
    right[-1, -1] = 1.0
    return _pair(mdp.make_discrete_model([np.eye(n)], [np.stack([stay, right])]))


def test_reachability__counts_steps_to_the_goal():
    st, model = _line(4)
    reach = reachability(st, model, [np.eye(4)[3]], threshold=0.5, depth=4)[0]
    # row i: the states from which the goal is reachable within i steps
    want = [[0, 0, 0, 1], [0, 0, 1, 1], [0, 1, 1, 1], [1, 1, 1, 1]]
    np.testing.assert_array_equal(np.asarray(reach), want)


def test_inductive_value__penalises_leaving_the_reachable_set():
    st, model = _line(4)
    reach = reachability(st, model, [np.eye(4)[3]], threshold=0.5, depth=4)
    q = (jnp.asarray(np.eye(4)[1]),)
    # from state 1 (2 steps away): m = 1, states 2 and 3 keep the goal in reach
    good = inductive_value(q, (jnp.asarray(np.eye(4)[2]),), reach, 1e-3)
    bad = inductive_value(q, (jnp.asarray(np.eye(4)[1]),), reach, 1e-3)
    assert float(good) == 0.0
    np.testing.assert_allclose(bad, np.log(1e-3), rtol=1e-12)
    pols = mdp.enumerate_policies(st.num_controls, 2)
    iv = np.asarray(all_policies_inductive_value(st, model, q, pols, reach, 1e-3))
    # (stay, stay) leaves the set twice, (right, right) never
    np.testing.assert_allclose(iv, [2 * np.log(1e-3), np.log(1e-3), 0.0, 0.0], rtol=1e-12)


def test_reachability__rejects_bad_input():
    st, model = _line(3)
    with pytest.raises(ValueError, match="depth"):
        reachability(st, model, [np.eye(3)[2]], depth=0)
    with pytest.raises(ValueError, match="goals"):
        reachability(st, model, [np.eye(4)[2]])
