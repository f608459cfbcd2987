"""One vocabulary: the model classes, their constructors and addresses, save and load."""

import pickle

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aifjax as ax
from aifjax import mdp
from tests.aifjax.randmodels import rand_stochastic, random_categorical_model

jax.config.update("jax_enable_x64", True)

_RNG = np.random.default_rng(3)
_A = [rand_stochastic(_RNG, (2, 3)).T, rand_stochastic(_RNG, (2, 4, 3)).transpose(2, 0, 1)]
_B = [rand_stochastic(_RNG, (2, 2, 2)).transpose(2, 1, 0), rand_stochastic(_RNG, (3, 4, 4))]
# pymdp layout: B_f (next, prev, action)
_B_PYMDP = [_B[0], np.moveaxis(_B[1], (0, -1), (-1, 0))]


def test_structure__static_pytree_so_jit_takes_the_model_or_the_structure():
    model = ax.from_pymdp(_A, _B_PYMDP, A_dependencies=[[0], [0, 1]])
    assert isinstance(model, ax.DiscreteModel) and hash(model.structure)
    assert ax.Structure not in {type(x) for x in jax.tree.leaves(model)}
    obs = jnp.asarray([1, 2])
    eager = mdp.infer_states(model, model.initial, obs)
    jitted = jax.jit(mdp.infer_states)(model, model.initial, obs)
    for x, y in zip(eager, jitted, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-12)
    st = jax.jit(lambda s, x: x * len(s.num_states))(model.structure, 1.0)  # a static argument
    assert float(st) == 2.0
    edited = jax.tree.map(lambda x: x, model)
    assert edited.structure == model.structure


def test_from_pymdp__refuses_other_layouts_with_the_fix():
    with pytest.raises(ValueError, match=r"leading batch axis .* pass B\[0\]\[0\]"):
        ax.from_pymdp(_A[:1], [_B_PYMDP[0][None]])
    swapped = np.swapaxes(_B_PYMDP[1], 0, 1)
    with pytest.raises(ValueError, match=r"np.swapaxes\(B\[1\], 0, 1\)"):
        ax.from_pymdp(_A, [_B_PYMDP[0], swapped], A_dependencies=[[0], [0, 1]])


def test_from_model__the_factorised_model_is_a_special_case():
    model, _ = random_categorical_model(np.random.default_rng(4), f=2, s=3, o=3, a=2)
    # a per-state preference that is an outcome preference: A^T c
    c = np.asarray([0.0, 1.0, -2.0])
    lp = jnp.stack([model.obs.matrix[f].T @ c for f in range(2)])
    model = model._replace(log_preference=lp)
    dm = mdp.from_model(model)
    obs = jnp.asarray([2, 0])
    post = ax.infer_states(model, model.initial, obs)
    dpost = ax.infer_states(dm, tuple(model.initial), obs)
    np.testing.assert_allclose(np.stack(dpost), post, rtol=1e-12)
    np.testing.assert_allclose(
        np.stack(ax.predict(dm, dpost, jnp.asarray([1]))), ax.predict(model, post, 1), rtol=1e-12
    )
    one, _ = jax.jit(ax.one_step_efe)(model, post, jnp.ones(2), 1.0)
    terms = jax.jit(ax.all_policies_efe)(dm, dpost, ax.enumerate_policies([2], 1))
    np.testing.assert_allclose(terms.utility, one.utility, rtol=1e-10)
    np.testing.assert_allclose(terms.info_gain, one.info_gain, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(terms.g, one.g, rtol=1e-10)


def test_enumerate_policies__one_function_for_joint_and_factored_actions():
    np.testing.assert_array_equal(
        ax.enumerate_policies(3, 2)[:, :], ax.enumerate_policies([3], 2)[:, :, 0]
    )
    assert ax.enumerate_policies((2, 3), 2).shape == (36, 2, 2)


def test_deterministic_selection__one_meaning_in_both_agents():
    # exhaustive depth 2: the marginal's argmax and the best policy's first action can differ;
    # "deterministic" + "marginal" is pymdp's argmax of the first-action marginal in both agents
    model, _ = random_categorical_model(np.random.default_rng(5), f=1, s=3, o=3, a=3)
    obs = jnp.asarray([1])
    for mode in ("marginal", "full"):
        cfg = ax.AgentConfig(planner="exhaustive", depth=2, discount=1.0, lam=1.0, gamma=1.0,
                             sampling_mode=mode)  # fmt: skip
        agent = ax.make_agent(cfg)
        _, action, tr = jax.jit(agent.step)(jax.random.key(0), model, agent.init(model), obs)
        want = (
            np.argmax(tr.action_probs) if mode == "marginal" else tr.policies[np.argmax(tr.q_pi), 0]
        )
        assert int(action) == int(want)
    assert ax.AgentConfig().alpha == ax.DiscreteAgentConfig().alpha == 16.0
    assert ax.AgentConfig().gamma == ax.DiscreteAgentConfig().gamma == 16.0


def test_save_load__both_agents_round_trip_and_step_the_same(tmp_path):
    model, _ = random_categorical_model(np.random.default_rng(6), f=2, s=3, o=3, a=2)
    agent = ax.make_agent(ax.AgentConfig(horizon=4, learn_transitions=True))
    key, obs = jax.random.key(1), jnp.asarray([0, 2])
    state, _, _ = agent.step(key, model, agent.init(model), obs)
    ax.save(tmp_path / "a.pkl", agent, state)
    agent2, state2 = ax.load(tmp_path / "a.pkl")
    out1, out2 = agent.step(key, model, state, obs), agent2.step(key, model, state2, obs)
    for x, y in zip(out1, out2, strict=True):
        for u, v in zip(jax.tree.leaves(x), jax.tree.leaves(y), strict=True):
            np.testing.assert_array_equal(u, v)
    dm = mdp.from_model(model._replace(log_preference=jnp.zeros((2, 3))))
    dagent = ax.make_discrete_agent(dm, ax.DiscreteAgentConfig(depth=2))
    learned = mdp.Learned((jnp.asarray(dm.likelihoods[0]) + 1.0, None), (None, None))
    dstate = dagent.init(dm, learned)
    ax.save(tmp_path / "d.pkl", dagent, dstate)
    dagent2, dstate2 = ax.load(tmp_path / "d.pkl")
    np.testing.assert_array_equal(dagent2.policies, dagent.policies)
    a1 = dagent.step(key, dm, dstate, obs)[1]
    a2 = dagent2.step(key, dm, dstate2, obs)[1]
    np.testing.assert_array_equal(a1, a2)
    (tmp_path / "x.pkl").write_bytes(pickle.dumps({"x": 1}))
    with pytest.raises(ValueError, match=r"not an agent saved by aifjax\.save"):
        ax.load(tmp_path / "x.pkl")


def test_top_level__one_address_per_name():
    assert ax.infer_states is ax.filtering.infer_states
    assert ax.enumerate_policies is ax.policy.enumerate_policies
    assert ax.Learned is mdp.Learned and ax.from_pymdp is mdp.from_pymdp
    assert not hasattr(ax, "EFEComponents") and not hasattr(ax, "PolicyTerms")


def test_sources__hold_no_application_vocabulary():
    import re
    from pathlib import Path

    words = re.compile(
        r"\bSPEC\b|published code|load_score_fn|traffic|junction|vehicle|\bSUMO\b", re.I
    )
    for path in sorted(Path(ax.__file__).parent.glob("*.py")):
        hits = [i + 1 for i, line in enumerate(path.read_text().splitlines()) if words.search(line)]
        assert not hits, f"{path.name} lines {hits} use the traffic application's words"
