"""surrogate.kernels (the numpy evaluation of fitted kernels used by GP predictions) agrees with scikit-learn to
round-off for every kernel the project fits, and a GP's predictions are unchanged."""
from __future__ import annotations

import numpy as np
import pytest
from sklearn.gaussian_process import kernels as K

from surrogate import kernels
from surrogate.gp import _make_kernel, fit_gp

RNG = np.random.default_rng(0)
X, Y = RNG.uniform(-1, 1, (7, 3)), RNG.uniform(-1, 1, (11, 3))


@pytest.mark.parametrize("kern", [
    _make_kernel("quad+matern52", 3), _make_kernel("matern52", 3), _make_kernel("matern32", 3), _make_kernel("rbf", 3),
    K.ConstantKernel(2.0) * K.Matern(length_scale=[0.3, 2.0, 7.0], nu=0.5) + K.WhiteKernel(0.1),
    K.ConstantKernel(0.5) * K.RBF(length_scale=1.3) + K.DotProduct(0.7) ** 3,
])
def test_cross_and_diag_match_scikit_learn(kern):
    kern = kern.clone_with_theta(kern.theta + RNG.normal(0, 0.3, kern.theta.shape))
    np.testing.assert_allclose(kernels.cross(kern, X, Y), kern(X, Y), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(kernels.diag(kern, X), kern.diag(X), rtol=1e-12, atol=1e-12)


def test_an_unknown_kernel_falls_back_to_scikit_learn():
    kern = K.ExpSineSquared(1.0, 2.0) + K.WhiteKernel(0.2)
    np.testing.assert_allclose(kernels.cross(kern, X, Y), kern(X, Y), rtol=1e-12)
    np.testing.assert_allclose(kernels.diag(kern, X), kern.diag(X), rtol=1e-12)


def test_gp_predictions_are_those_of_scikit_learn():
    x = RNG.uniform(0, 1, (20, 2))
    y = np.sin(3 * x[:, 0]) + x[:, 1] ** 2 + RNG.normal(0, 0.05, 20)
    gp = fit_gp(x, y, [0, 0], [1, 1], n_restarts=1)
    xc = RNG.uniform(-1, 1, (9, 2))
    mean, sd = gp.predict_coded(xc, include_noise=True)
    m_ref, s_ref = gp.gpr.predict(xc, return_std=True)
    np.testing.assert_allclose(mean, m_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(sd, s_ref, rtol=1e-6, atol=1e-9)


def test_a_gp_with_its_prediction_cache_pickles():
    import pickle

    x = RNG.uniform(0, 1, (12, 2))
    gp = fit_gp(x, x[:, 0] + x[:, 1] ** 2, [0, 0], [1, 1], n_restarts=0)
    before = gp.predict_coded(x[:3])
    again = pickle.loads(pickle.dumps(gp))
    np.testing.assert_array_equal(again.predict_coded(x[:3])[0], before[0])


@pytest.mark.parametrize("kind", ["quad+matern52", "matern32", "rbf"])
def test_the_cross_over_length_scale_factors_is_each_scaled_kernel(kind):
    """One call for every part of a length-scale mixture (surrogate.gp.integrate_length_scales)."""
    kern = _make_kernel(kind, 3)
    kern = kern.clone_with_theta(kern.theta + RNG.normal(0, 0.3, kern.theta.shape))
    f = (0.3, 1.0, 1.7)
    got = kernels.compile_cross(kern, Y, f)(X)
    want = np.stack([kern.clone_with_theta(kernels._scaled_theta(kern, fi))(X, Y) for fi in f])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kind", ["quad+matern52", "quad+matern32", "matern52", "rbf"])
def test_the_parts_cross_and_diag_are_each_kernel_s(kind):
    """One call for P kernels of one structure, other hyper-parameters (surrogate.gp.sample_hyperparameters)."""
    base = _make_kernel(kind, 3)
    ks = [base.clone_with_theta(base.theta + RNG.normal(0, 0.4, base.theta.shape)) for _ in range(5)]
    got = kernels.compile_cross_parts(ks, Y)(X)
    np.testing.assert_allclose(got, np.stack([k(X, Y) for k in ks]), rtol=1e-12, atol=1e-12)
    d = kernels.compile_diag_parts(ks)(X)
    np.testing.assert_allclose(d, np.stack([k.diag(X) for k in ks]), rtol=1e-12, atol=1e-12)
