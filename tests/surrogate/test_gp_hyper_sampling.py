"""surrogate.gp.sample_hyperparameters: every kernel hyper-parameter integrated over by MCMC under the marginal
likelihood (issue #38: the fitted amplitudes and noise, not only the length scales, are uncertain on ~60 piles),
and how demcal fit and the co-kriging take it."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

from surrogate.gp import HYPERPARAMETERS, fit_gp, sample_hyperparameters, with_hyperparameters

RNG = np.random.default_rng(7)
X = RNG.uniform(-1, 1, (60, 3))
NOISE_SD = 0.3
Y = X[:, 0] ** 3 + 0.5 * X[:, 1] * X[:, 2] + NOISE_SD * RNG.standard_normal(60)
XT = RNG.uniform(-1, 1, (20, 3))


@pytest.fixture(scope="module")
def gp():
    return fit_gp(X, Y, -np.ones(3), np.ones(3), coded=True, seed=1)


@pytest.fixture(scope="module")
def sampled(gp):
    return sample_hyperparameters(gp, n_parts=12, steps=300, seed=3)


def test_the_parts_differ_in_every_hyper_parameter_within_the_kernel_s_bounds(gp, sampled):
    thetas = np.array([r.kernel_.theta for _, r in sampled.mixture])
    b = gp.gpr.kernel_.bounds
    assert thetas.shape == (12, len(gp.gpr.kernel_.theta)) and not gp.mixture
    assert np.all(thetas >= b[:, 0] - 1e-12) and np.all(thetas <= b[:, 1] + 1e-12)
    free = b[:, 1] - b[:, 0] > 0
    assert np.all(thetas[:, free].std(0) > 0)  # amplitudes, length scales and noise all vary
    np.testing.assert_allclose([w for w, _ in sampled.mixture], 1 / 12)


def test_the_noise_parts_sit_around_the_true_scatter(sampled):
    sd = np.sqrt([r.kernel_.k2.noise_level * r._y_train_std**2 for _, r in sampled.mixture])
    assert np.median(sd) == pytest.approx(NOISE_SD, rel=0.25)


def test_the_moments_are_the_mixture_s_each_part_with_its_own_noise(sampled):
    m, s = sampled.predict_coded(XT)
    parts = [(r.predict(XT, return_std=True), r.kernel_.k2.noise_level * r._y_train_std**2)
             for _, r in sampled.mixture]
    pm = np.array([p[0][0] for p in parts])
    pv = np.array([p[0][1] ** 2 - p[1] for p in parts])
    noise = np.array([p[1] for p in parts])
    mbar = pm.mean(0)
    np.testing.assert_allclose(m, mbar, rtol=1e-8)
    np.testing.assert_allclose(s**2, (pv + (pm - mbar) ** 2).mean(0), rtol=1e-6)
    _, s_new = sampled.predict_coded(XT, include_noise=True)
    np.testing.assert_allclose(s_new**2, s**2 + noise.mean(), rtol=1e-6)


def test_seeded_and_pickled(gp, sampled):
    again = sample_hyperparameters(gp, n_parts=12, steps=300, seed=3)
    np.testing.assert_array_equal([r.kernel_.theta for _, r in again.mixture],
                                  [r.kernel_.theta for _, r in sampled.mixture])
    a = sampled.predict_coded(XT)
    b = pickle.loads(pickle.dumps(sampled)).predict_coded(XT)
    np.testing.assert_allclose(a, b, rtol=1e-12)


def test_with_hyperparameters_names_the_allowed_treatments(gp):
    assert with_hyperparameters(gp, "fitted") is gp
    assert with_hyperparameters(gp, "integrated").mixture_factors
    with pytest.raises(ValueError, match="'plugin' is not known: allowed " + ", ".join(HYPERPARAMETERS)):
        with_hyperparameters(gp, "plugin")


def test_demcal_fit_samples_only_for_its_final_posterior():
    from inference.fit import FitSettings
    from inference.fit.loop import fit_surrogates
    from surrogate.coding import Factor

    st = FitSettings([Factor(n, -1.0, 1.0) for n in ("a", "b", "c")], ("repose_angle",), 60,
                     length_scales="sampled")
    Yc = Y[:, None]
    loop, = fit_surrogates(X, Yc, st, 3)
    final, = fit_surrogates(X, Yc, st, 3, final=True)
    assert loop.mixture_factors and not final.mixture_factors and len(final.mixture) > 1
    with pytest.raises(ValueError, match="length_scales 'all' is not known: allowed integrated, sampled, fitted"):
        FitSettings([Factor("a", 0.0, 1.0)], ("repose_angle",), 12, length_scales="all")


def test_the_cokriging_refuses_an_unknown_treatment_before_fitting():
    from surrogate.cokriging import fit_cokriging

    with pytest.raises(ValueError, match="length_scales 'x' is not known"):
        fit_cokriging(X, Y, X[:10], Y[:10], -np.ones(3), np.ones(3), ("a", "b", "c"), length_scales="x")
