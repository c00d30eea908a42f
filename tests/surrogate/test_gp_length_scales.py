"""surrogate.gp.integrate_length_scales: a GP whose length scales are integrated over a grid (issue #38: the plug-in
GP under-stated its error at the SBC truths), and demcal fit's choice of it."""
from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from surrogate.gp import LENGTH_SCALE_FACTORS, fit_gp, integrate_length_scales

RNG = np.random.default_rng(4)
X = RNG.uniform(-1, 1, (40, 3))
F = X[:, 0] ** 3 + 0.5 * X[:, 1] * X[:, 2]
Y = F + 0.3 * RNG.standard_normal(40)
XT = RNG.uniform(-1, 1, (25, 3))


@pytest.fixture(scope="module")
def gp():
    return fit_gp(X, Y, -np.ones(3), np.ones(3), coded=True, seed=1)


def test_one_factor_of_one_is_the_fitted_gp(gp):
    one = integrate_length_scales(gp, factors=(1.0,))
    for a, b in zip(one.predict_coded(XT), gp.predict_coded(XT)):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)
    assert one.noise_variance == gp.noise_variance and not gp.mixture  # the fitted GP is left as it was


def test_the_parts_are_weighted_by_their_marginal_likelihood_and_the_moments_are_the_mixture_s(gp):
    mix = integrate_length_scales(gp)
    w = np.array([w for w, _ in mix.mixture])
    lml = np.array([gp.gpr.log_marginal_likelihood(r.kernel_.theta) for _, r in mix.mixture])
    np.testing.assert_allclose(w, np.exp(lml - lml.max()) / np.exp(lml - lml.max()).sum(), rtol=1e-2)
    assert w.sum() == pytest.approx(1.0)
    ls = [np.exp(r.kernel_.theta) for _, r in mix.mixture]  # only the length scales change, by the grid's factors
    assert 3 <= len(mix.mixture) <= len(LENGTH_SCALE_FACTORS) and not np.allclose(ls[0], ls[-1])
    assert set(mix.mixture_factors) <= set(LENGTH_SCALE_FACTORS) and min(w) >= 1e-3
    m, s = mix.predict_coded(XT[:3])
    parts = [r.predict(XT[:3], return_std=True) for _, r in mix.mixture]
    pm = np.array([p[0] for p in parts])
    pv = np.array([p[1] ** 2 for p in parts]) - gp.noise_variance
    np.testing.assert_allclose(m, w @ pm, rtol=1e-8)
    np.testing.assert_allclose(s**2, w @ (pv + (pm - w @ pm) ** 2), rtol=1e-6)


def test_a_pickled_mixture_predicts_the_same(gp):
    mix = integrate_length_scales(gp)
    a = mix.predict_coded(XT)
    b = pickle.loads(pickle.dumps(mix)).predict_coded(XT)
    np.testing.assert_allclose(a, b, rtol=1e-12)


def test_the_fit_integrates_by_default_and_an_old_fit_resumes_only_as_fitted(tmp_path):
    from inference.fit import FitSettings
    from inference.fit.loop import FitMismatch, check_state
    from surrogate.coding import Factor

    st = FitSettings([Factor("a", 0.0, 1.0)], ("repose_angle",), 12)
    assert st.length_scales == "integrated" and st.identity()["length_scales"] == "integrated"
    with pytest.raises(ValueError, match="length_scales 'plugin' is not known: allowed integrated, sampled, fitted"):
        FitSettings([Factor("a", 0.0, 1.0)], ("repose_angle",), 12, length_scales="plugin")
    old = {k: v for k, v in st.identity().items() if k != "length_scales"}  # settings.json of a fit before #38
    (tmp_path / "settings.json").write_text(json.dumps(old))
    with pytest.raises(FitMismatch, match="length_scales: stored 'fitted', asked 'integrated'"):
        check_state(tmp_path, st.identity())
    fitted = FitSettings([Factor("a", 0.0, 1.0)], ("repose_angle",), 12, length_scales="fitted")
    check_state(tmp_path, fitted.identity())
