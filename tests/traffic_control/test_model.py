"""The model file: TOML round-trip against the published npz, validation errors, Eq. 7."""

import copy
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal

import aifjax as ax
from aifjax.epistemic import gaussian_mi_table, mi_tables
from sumo_bridge.config import ConfigError, read_toml
from traffic_control.model import (
    core_model,
    log_preference,
    model_from_dict,
    transitions,
)
from traffic_control.model_file import PAPER_MODEL, dumps_toml, load_model


@pytest.fixture(scope="module")
def raw():
    return read_toml(PAPER_MODEL)


def test_paper_toml__equals_frozen_params_exactly(reference_dir):
    frozen = np.load(reference_dir / "frozen_params.npz")
    spec = load_model()
    np.testing.assert_array_equal(np.asarray(spec.model.means), frozen["MEANS"])
    np.testing.assert_array_equal(np.asarray(spec.model.sigmas), frozen["SIGMAS"])
    np.testing.assert_array_equal(np.asarray(spec.model.pref_cov), frozen["SIGMAS"][0])


def test_paper_toml__constants():
    spec = load_model()
    m = spec.model
    np.testing.assert_array_equal(m.pref_mean, [5.0, 14.0, 0.0])
    np.testing.assert_array_equal(m.initial_belief, [[0.5, 0.4, 0.08, 0.01, 0.01, 0.0]] * 2)
    assert float(m.gamma) == 0.99 and float(m.lam) == 0.5 and float(m.co2_scale) == 0.001
    assert spec.reference.horizon == 500 and spec.paper.horizon == 500
    # EW differs from NS in row 3 of red and row 6 of green only (SPEC 6.1).
    red_diff = np.nonzero((np.asarray(m.t_red[0]) != np.asarray(m.t_red[1])).any(1))[0]
    green_diff = np.nonzero((np.asarray(m.t_green[0]) != np.asarray(m.t_green[1])).any(1))[0]
    assert red_diff.tolist() == [2] and green_diff.tolist() == [5]
    np.testing.assert_array_equal(m.t_red[1, 2], [0, 0, 0.40, 0.50, 0.08, 0.02])


def test_transitions__action_gives_green_to_its_direction():
    m = load_model().model
    t = transitions(m)
    assert t.shape == (2, 2, 6, 6)
    np.testing.assert_array_equal(t[0, 0], m.t_green[0])
    np.testing.assert_array_equal(t[0, 1], m.t_red[1])
    np.testing.assert_array_equal(t[1, 0], m.t_red[0])
    np.testing.assert_array_equal(t[1, 1], m.t_green[1])


def test_core_model__likelihood_matches_scipy():
    m = load_model().model
    o = jnp.asarray([11.0, 25.3, 2.0])
    expected = [
        multivariate_normal(np.asarray(m.means[j]), np.asarray(m.sigmas[j])).logpdf(np.asarray(o))
        for j in range(6)
    ]
    got = ax.log_likelihood(jax.tree.map(lambda x: x[0], core_model(m).obs), o)
    np.testing.assert_allclose(got, expected, rtol=1e-12)


def test_log_preference__eq7_and_reference_scaling():
    m = load_model().model
    means, sigmas = np.asarray(m.means), np.asarray(m.sigmas)
    cov = sigmas[0]
    inv = np.linalg.inv(cov)
    expected = []
    for j in range(6):
        diff = np.array([5.0, 14.0, 0.0]) - means[j]
        expected.append(
            -0.5
            * (
                3 * np.log(2 * np.pi)
                + np.log(np.linalg.det(cov))
                + np.trace(inv @ sigmas[j])
                + diff @ inv @ diff
            )
        )
    np.testing.assert_allclose(log_preference(m), expected, rtol=1e-12)
    l = np.array(expected) - max(expected)
    l /= abs(l.min())
    np.testing.assert_allclose(l, [0, -0.01220, -0.08087, -0.19058, -0.40481, -1], atol=1e-5)


def test_dumps_toml__round_trips(raw):
    again = tomllib.loads(dumps_toml(raw))
    assert again == raw
    a, b = model_from_dict(again).model, model_from_dict(raw).model
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        (("model", "means"), [[1.0, 2.0]], r"model\.means.*shape"),
        (("model", "sigmas"), "abc", r"model\.sigmas"),
        (("model", "initial_belief"), [[0.5] * 6] * 2, r"model\.initial_belief"),
        (("model", "transitions", "EW", "red"), [[0.5] * 6] * 6, r"transitions\.EW\.red"),
        (("model", "policy", "gamma"), 1.5, r"model\.policy\.gamma"),
        (("modes", "aif", "mi_estimator"), "magic", r"mi_estimator"),
        (("modes", "aif", "depth"), 0, r"modes\.aif\.depth"),
        (("fit", "count_bin_edges"), [0, 1, 2], r"count_bin_edges"),
    ],
)
def test_model_from_dict__bad_field_is_named(raw, path, value, match):
    bad = copy.deepcopy(raw)
    d = bad
    for p in path[:-1]:
        d = d[p]
    d[path[-1]] = value
    with pytest.raises((ValueError, KeyError), match=match):
        model_from_dict(bad)


def test_model_from_dict__missing_field_is_named(raw):
    bad = copy.deepcopy(raw)
    del bad["model"]["preference"]["cov"]
    with pytest.raises(
        ConfigError, match=r"<model>: model field 'model\.preference\.cov' is missing"
    ):
        model_from_dict(bad)


def test_load_model__names_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[model\n")
    with pytest.raises(ValueError, match=r"broken\.toml"):
        load_model(path)


def test_core_model__one_factor_per_direction_and_jit_equals_eager():
    m = load_model().model
    cm = core_model(m)
    obs = ax.gaussian_obs(m.means, m.sigmas)
    lp = ax.gaussian_log_preference(obs, m.pref_mean, m.pref_cov)
    trans = transitions(m)  # (A, D, S, S)
    for d in range(2):
        np.testing.assert_array_equal(cm.obs.means[d], m.means)
        np.testing.assert_array_equal(cm.log_preference[d], lp)
        for a in range(2):
            np.testing.assert_array_equal(cm.transitions[d, a], trans[a, d])
    np.testing.assert_array_equal(cm.initial, m.initial_belief)
    want_k = gaussian_mi_table(obs, "bhattacharyya").kernel
    np.testing.assert_allclose(mi_tables(cm.obs, "bhattacharyya").kernel[1], want_k, rtol=1e-12)
    # the reference controller's Eq. 7 (inverse and slogdet) agrees with the core's to rounding
    np.testing.assert_allclose(log_preference(m), lp, rtol=1e-13)
    jitted = jax.jit(core_model)(m)
    for e, j in zip(jax.tree.leaves(cm), jax.tree.leaves(jitted), strict=True):
        np.testing.assert_allclose(j, e, rtol=1e-12, atol=1e-300)
