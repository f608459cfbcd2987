"""aifjax.mdp with a Gaussian and a categorical modality on one factor, against numpy."""

import jax
import jax.numpy as jnp
import numpy as np
from scipy.stats import multivariate_normal

import aifjax as ax
from aifjax import learning, mdp
from aifjax.epistemic import categorical_mi, gaussian_mi_table, kernel_mixture_mi
from aifjax.mdp_agent import DiscreteAgentConfig, make_discrete_agent

_MEANS = np.array([[0.0, 0.0], [2.0, 1.0], [4.0, -1.0]])
_COVS = np.stack([np.eye(2) * (0.5 + i) for i in range(3)])
_GAUSS = ax.gaussian_obs(_MEANS, _COVS)
_CAT = np.array([[0.8, 0.1, 0.3], [0.2, 0.9, 0.7]])  # (O=2, S=3)
_B = np.stack([np.eye(3), np.roll(np.eye(3), 1, axis=1)])  # stay / advance
_LP = np.asarray(ax.gaussian_log_preference(_GAUSS, np.array([4.0, -1.0]), np.eye(2)))
_C = np.array([0.0, 1.0])
_MODEL = mdp.make_discrete_model(
    [_GAUSS, _CAT], [_B], [_LP, _C], [np.array([0.5, 0.3, 0.2])], a_deps=[[0], [0]]
)
_ST = _MODEL.structure
_OBS = (jnp.asarray([1.8, 0.7]), jnp.asarray(1))


def test_infer_states__is_bayes_with_both_modalities():
    q = mdp.infer_states(_MODEL, _MODEL.initial, _OBS)[0]
    lik = np.array([multivariate_normal(_MEANS[j], _COVS[j]).pdf([1.8, 0.7]) for j in range(3)])
    want = np.array([0.5, 0.3, 0.2]) * lik * _CAT[1]
    np.testing.assert_allclose(q, want / want.sum(), rtol=1e-10)


def test_policy_efe__sums_both_modalities_terms():
    q = (jnp.asarray([0.2, 0.5, 0.3]),)
    terms = mdp.policy_efe(_MODEL, q, jnp.asarray([[1]]))
    nxt = np.asarray(q[0]) @ _B[1]
    util = nxt @ _LP + (_CAT @ nxt) @ _C
    info = kernel_mixture_mi(jnp.asarray(nxt), gaussian_mi_table(_GAUSS).kernel) + categorical_mi(
        jnp.asarray(nxt), jnp.asarray(_CAT)
    )
    np.testing.assert_allclose(terms.utility, util, rtol=1e-10)
    np.testing.assert_allclose(terms.info_gain, info, rtol=1e-10)


def test_agent__learns_the_gaussian_by_niw_and_jits():
    niw = learning.niw_prior(_MEANS, _COVS, kappa=1.0)
    learned = mdp.Learned((niw, None), (None,))
    agent = make_discrete_agent(_ST, DiscreteAgentConfig(depth=1))
    state = agent.init(_MODEL, learned)
    step = jax.jit(agent.step)
    new, action, trace = step(jax.random.key(0), _MODEL, state, _OBS)
    want = learning.learn_gaussian(niw, _OBS[0], trace.posterior[0])
    for x, y in zip(new.learned.p_a[0], want, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-10)
    eager = agent.step(jax.random.key(0), _MODEL, state, _OBS)
    for x, y in zip(jax.tree.leaves(eager), jax.tree.leaves((new, action, trace)), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-12)
    assert trace.q_pi.shape == (2,)


def test_bad_gaussian_modality__names_the_field():
    import pytest

    with pytest.raises(ValueError, match=r"likelihoods\[0\] \(Gaussian\)"):
        mdp.make_discrete_model([_GAUSS], [_B, np.eye(2)[None]], a_deps=[[0, 1]])
    with pytest.raises(ValueError, match=r"log_c\[0\]"):
        mdp.make_discrete_model([_GAUSS], [_B], [np.zeros(2)])
