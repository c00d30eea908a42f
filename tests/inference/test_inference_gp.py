"""surrogate.gp: fit, prediction, honest LOO, PRESS of the quadratic."""
import numpy as np
import pytest

from surrogate.gp import code, compare_loo, decode, fit_gp, loo_cv, quadratic_press


def _toy(n=25, noise=0.05, seed=1):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (n, 2))
    f = lambda x: np.sin(2 * x[:, 0]) + 0.5 * x[:, 1] ** 2
    return X, f(X) + noise * rng.standard_normal(n), f


@pytest.mark.parametrize("kernel", ["matern52", "rbf", "quad+matern52"])
def test_gp_recovers_smooth_function(kernel):
    X, y, f = _toy()
    gp = fit_gp(X, y, [-1, -1], [1, 1], ["a", "b"], coded=True, kernel=kernel, n_restarts=1)
    Xt = np.random.default_rng(2).uniform(-0.8, 0.8, (200, 2))
    m, sd = gp.predict_coded(Xt)
    assert np.sqrt(np.mean((m - f(Xt)) ** 2)) < 0.1
    # sd of the mean response excludes the noise; with noise it is larger by the white term
    _, sdn = gp.predict_coded(Xt, include_noise=True)
    assert np.allclose(sdn**2, sd**2 + gp.noise_variance, rtol=1e-6, atol=1e-10)
    assert 0.01 < np.sqrt(gp.noise_variance) < 0.15  # true noise sd 0.05


def test_fast_prediction_matches_sklearn(paper_gp):
    Xc = np.random.default_rng(0).uniform(-1, 1, (50, 3))
    m, sd = paper_gp.predict_coded(Xc, include_noise=True)
    m2, sd2 = paper_gp.gpr.predict(Xc, return_std=True)
    assert np.allclose(m, m2, atol=1e-10) and np.allclose(sd, sd2, atol=1e-8)
    # natural units go through the coding
    nat = decode(Xc, paper_gp.lower, paper_gp.upper)
    assert np.allclose(paper_gp.predict(nat)[0], paper_gp.predict_coded(Xc)[0])
    assert np.allclose(code(nat, paper_gp.lower, paper_gp.upper), Xc)


def test_gp_interpolates_design_runs(paper_gp, bbd_arrays):
    X, y, _ = bbd_arrays
    m, _ = paper_gp.predict(X)
    # the five centre replicates have sd ~0.13: the GP must smooth them, not reproduce each
    assert np.sqrt(np.mean((m - y) ** 2)) < 0.4
    assert 0.05 < np.sqrt(paper_gp.noise_variance) < 0.3


def test_loo_is_an_honest_refit():
    X, y, _ = _toy(n=12)
    gp = fit_gp(X, y, [-1, -1], [1, 1], coded=True, kernel="matern52", n_restarts=0, seed=3)
    loo = loo_cv(gp)
    i = 4
    keep = np.arange(12) != i
    sub = fit_gp(X[keep], y[keep], [-1, -1], [1, 1], coded=True, kernel="matern52", n_restarts=0, seed=3 + 1 + i)
    assert float(loo["predicted"][i]) == pytest.approx(float(sub.predict_coded(X[i:i + 1])[0][0]), abs=1e-8)
    assert float(loo["rmse"]) == pytest.approx(np.sqrt(np.mean(loo["residual"].values ** 2)))


def test_quadratic_press_equals_refits_and_rsm(bbd_arrays, paper_rsm):
    X, y, f = bbd_arrays
    Xc = np.column_stack([a.to_coded(X[:, j]) for j, a in enumerate(f)])
    q = quadratic_press(Xc, y)
    from surrogate.gp import quadratic_terms

    M, _ = quadratic_terms(Xc)
    for i in (0, 3, 8):
        keep = np.arange(len(y)) != i
        b, *_ = np.linalg.lstsq(M[keep], y[keep], rcond=None)
        assert float(q["residual"][i]) == pytest.approx(y[i] - M[i] @ b, abs=1e-9)
    assert float(q["press"]) == pytest.approx(paper_rsm.press, rel=1e-9)
    assert float(q["pred_r2"]) == pytest.approx(paper_rsm.pred_r2, rel=1e-9)


def test_compare_loo_on_paper_data(paper_gp):
    c = compare_loo(paper_gp, loo_cv(paper_gp, n_restarts=0))
    gp_rmse, rsm_rmse = c["loo_rmse"].values
    # reference: PRESS 13.66 for the quadratic on Table 5 (pred R^2 0.592) -> RMSE 0.896 deg
    assert rsm_rmse == pytest.approx(0.8964, abs=1e-3)
    assert 0.5 < gp_rmse < 2.0 and np.isfinite(c["pred_r2"].values).all()


def test_gp_bad_input():
    X, y, _ = _toy(n=10)
    with pytest.raises(ValueError, match="below high"):
        fit_gp(X, y, [0, 1], [1, 1])
    with pytest.raises(ValueError, match="kernel"):
        fit_gp(X, y, [-1, -1], [1, 1], kernel="cubic")
    with pytest.raises(ValueError, match="too few runs"):
        fit_gp(X[:3], y[:3], [-1, -1], [1, 1])
    y2 = y.copy()
    y2[0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        fit_gp(X, y2, [-1, -1], [1, 1])
