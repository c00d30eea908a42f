"""Multi-fidelity pieces (issue #38, item 3b): the AR(1) co-kriging predicts the expensive response better than a
GP of the same expensive runs alone where the cheap runs carry its shape (and worse would fail the test); the
level scale rho; the small-pile emulator recovers a known linear discrepancy and its noise; the fidelity choice
follows where the variance is; the multi-fidelity loop runs on emulators within its CPU budget."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from surrogate.cokriging import RHO_RANGE, estimate_rho, fit_cokriging
from surrogate.gp import fit_gp

LO, HI = -np.ones(3), np.ones(3)
NAMES = ("a", "b", "c")


def _f(x):
    return 28 + 1.5 * x[:, 0] + 1.0 * x[:, 1] + 4.5 * x[:, 2] + 1.5 * x[:, 2] ** 2 - 1.0 * x[:, 0] * x[:, 2] \
        + 0.8 * np.sin(2 * x[:, 1])


def _f_small(x):
    return _f(x) + 1.0 + 0.5 * x[:, 0] - 0.3 * x[:, 2]


def test_cokriging_beats_the_expensive_runs_alone_when_the_cheap_runs_carry_the_shape():
    rng = np.random.default_rng(0)
    Xs = rng.uniform(-1, 1, (36, 3))
    Xh = Xs[:8]
    ys, yh = _f_small(Xs) + rng.normal(0, 1.3, 36), _f(Xh) + rng.normal(0, 1.0, 8)
    ck = fit_cokriging(Xs, ys, Xh, yh, LO, HI, NAMES, n_restarts=1)
    alone = fit_gp(Xh, yh, LO, HI, NAMES, n_restarts=1)
    Xt = rng.uniform(-1, 1, (400, 3))
    m_ck, s_ck = ck.mean_sd(Xt)
    m_a, _ = alone.predict(Xt)
    rmse_ck, rmse_a = (np.sqrt(np.mean((m - _f(Xt)) ** 2)) for m in (m_ck, m_a))
    assert rmse_ck < 0.7 * rmse_a, (rmse_ck, rmse_a)
    cover = np.mean(np.abs(_f(Xt) - m_ck) < 1.645 * s_ck)
    assert 0.7 < cover <= 1.0, cover
    a, d = ck.level_variances(Xt)
    np.testing.assert_allclose(a + d, s_ck**2, rtol=1e-10)


def test_rho_is_the_level_scale_and_is_clipped():
    assert estimate_rho(np.array([10.0, 20.0]), np.array([12.0, 24.0])) == pytest.approx(1.2)
    assert estimate_rho(np.array([1.0, 1.0]), np.array([50.0, 50.0])) == RHO_RANGE[1]


class _Line:
    """A stand-in 2000-seed emulator: mean linear in the coded parameters, two observables."""

    names, observables = ("friction_pw", "friction_pp"), ("repose_angle", "pile_height")
    lower, upper = np.array([0.28, 0.30]), np.array([0.38, 0.60])
    cov = np.diag([1.0, 1e-8])

    def coded(self, X):
        return 2 * (np.atleast_2d(X) - self.lower) / (self.upper - self.lower) - 1

    def mean(self, X):
        z = self.coded(X)
        return np.column_stack([30 + 2 * z[:, 0] + 3 * z[:, 1], 0.02 + 0.002 * z[:, 1]])

    def sample(self, X, rng):
        return self.mean(X) + rng.standard_normal((len(np.atleast_2d(X)), 2)) * np.sqrt(np.diag(self.cov))


def _settings():
    opt = {"friction_pw": 0.31, "friction_pp": 0.424}
    out = {"optimum": opt}
    for n, (lo, hi) in {"friction_pw": (0.28, 0.38), "friction_pp": (0.30, 0.60)}.items():
        out[f"{n}_low"], out[f"{n}_high"] = {**opt, n: lo}, {**opt, n: hi}
    return out


def test_the_small_pile_emulator_recovers_a_known_linear_discrepancy_and_its_noise():
    from inference.sbc.two_fidelity import fit_small_pile_emulator

    hi, st, rng, rows = _Line(), _settings(), np.random.default_rng(1), []
    for s, p in st.items():
        x = np.array([[p["friction_pw"], p["friction_pp"]]])
        z = hi.coded(x)[0]
        m2 = hi.mean(x)[0]
        m1 = np.array([0.95 * m2[0] + 0.5 + 0.8 * z[0] - 0.4 * z[1], 0.8 * m2[1]])
        for k in range(40):
            rows.append({"n_seeds": 2000, "setting": s, **dict(zip(hi.observables, m2 + rng.normal(0, [1.0, 1e-4])))})
            rows.append({"n_seeds": 1000, "setting": s, **dict(zip(hi.observables, m1 + rng.normal(0, [1.2, 2e-4])))})
    small = fit_small_pile_emulator(hi, pd.DataFrame(rows), st)
    X = np.array([[0.3, 0.5], [0.36, 0.35]])
    z = hi.coded(X)
    want = np.column_stack([0.95 * hi.mean(X)[:, 0] + 0.5 + 0.8 * z[:, 0] - 0.4 * z[:, 1], 0.8 * hi.mean(X)[:, 1]])
    np.testing.assert_allclose(small.mean(X)[:, 0], want[:, 0], atol=0.4)
    np.testing.assert_allclose(small.mean(X)[:, 1], want[:, 1], rtol=0.02)
    np.testing.assert_allclose(small.sd, [1.2, 2e-4], rtol=0.15)
    assert small.fit["repose_angle"]["dof"] == 2 and small.describe()["n_seeds"] == 1000


class _FakeCK:
    def __init__(self, a, d):
        self.a, self.d = a, d

    def level_variances(self, x):
        return np.full(len(x), self.a), np.full(len(x), self.d)


class _Comp:
    observation_variance, discrepancy_variance = 0.1, 0.0


class _Lik:
    components = [_Comp()]


def test_the_fidelity_choice_follows_where_the_variance_is():
    from inference.sbc.multifidelity import choose_fidelity

    x = np.zeros((5, 3))
    assert choose_fidelity([_FakeCK(1.0, 0.01)], _Lik(), x, 1.0, 3.0)[0] == "small"
    assert choose_fidelity([_FakeCK(0.01, 1.0)], _Lik(), x, 1.0, 3.0)[0] == "high"


def test_the_multifidelity_loop_runs_on_emulators_within_its_cpu_budget(tmp_path):
    from inference.fit.loop import QUICK_SAMPLER
    from inference.sbc import fit_emulator, run_sbc
    from inference.sbc.multifidelity import multifidelity_method
    from inference.sbc.two_fidelity import SmallPileEmulator

    lo, hi = np.array([0.3, 0.05]), np.array([0.6, 0.17])
    rng = np.random.default_rng(0)
    X = lo + (hi - lo) * rng.random((120, 2))
    Y = np.column_stack([20 + 12 * X[:, 0] + 40 * X[:, 1], 400 - 90 * X[:, 0]]) + rng.normal(0, [0.8, 2.0], (120, 2))
    em = fit_emulator(X, Y, ["friction_pp", "rolling_friction_pp"], lo, hi, ("repose_angle", "bulk_density"))
    small = SmallPileEmulator(em, np.array([0.95, 0.97]), np.array([[0.5, 0.3, 0.2], [-1.0, 0.0, 0.5]]),
                              np.diag([1.2, 2.2]) ** 2, 1000, {})
    m = multifidelity_method(small, batch=2, small_batch=4, n_small=6, n_high=4, cost_small=30.0, cost_high=90.0,
                             loop_sampler=dict(QUICK_SAMPLER), final_sampler=dict(QUICK_SAMPLER), max_iterations=4)
    ds = run_sbc(m, em, tmp_path, n_truths=1, n_lab=6, budget=10, progress=False)
    cpu = float(ds["cpu_hours"][0]) * 3600
    assert 6 * 30 + 4 * 90 <= cpu <= 10 * 90, cpu
    assert int(ds["piles"][0]) >= 4 and "small piles" in str(ds["notes"].values[0])
    assert np.all(ds["rank"].values >= 0) and np.all(np.isfinite(ds["hdi_width"].values))
    assert np.all(ds["error"].values < 0.5), ds["error"].values
