"""SBC machinery (issue #38): the emulator recovers a known mean and noise and its intervals cover held-out piles;
ranks of an exact posterior are uniform and those of an over-confident one are not (the test can fail); a
killed SBC resumes with only the missing truths; demcal fit's loop runs against the emulator."""
from __future__ import annotations

import numpy as np
import pytest

from inference.sbc import EmulatedSimulator, MethodResult, coverage_table, fit_emulator, rank_uniformity, run_sbc
from inference.sbc import validate

LO, HI = np.array([0.3, 0.05]), np.array([0.6, 0.17])
OBS = ("repose_angle", "bulk_density")
SD = np.array([0.8, 2.0])
RHO = 0.6


def _truth_mean(X):
    a, b = X[:, 0], X[:, 1]
    return np.column_stack([20 + 12 * a + 40 * b - 30 * (b - 0.1) ** 2, 400 - 90 * a + 5 * a * b])


def _piles(n, seed):
    rng = np.random.default_rng(seed)
    X = LO + (HI - LO) * rng.random((n, 2))
    C = np.array([[1, RHO], [RHO, 1]]) * np.outer(SD, SD)
    return X, _truth_mean(X) + rng.standard_normal((n, 2)) @ np.linalg.cholesky(C).T


@pytest.fixture(scope="module")
def emulator():
    X, Y = _piles(150, 0)
    return fit_emulator(X, Y, ["friction_pp", "rolling_friction_pp"], LO, HI, OBS, source="synthetic")


def test_the_emulator_recovers_the_mean_and_the_correlated_noise(emulator):
    Xt = LO + (HI - LO) * np.random.default_rng(5).random((50, 2))
    err = np.abs(emulator.mean(Xt) - _truth_mean(Xt))
    assert np.all(err.max(0) < 0.6 * SD), err.max(0)
    np.testing.assert_allclose(emulator.sd, SD, rtol=0.2)
    corr = emulator.cov[0, 1] / np.prod(emulator.sd)
    assert abs(corr - RHO) < 0.15, corr
    draws = emulator.sample(np.repeat(Xt[:1], 4000, 0), np.random.default_rng(1))
    np.testing.assert_allclose(draws.std(0), emulator.sd, rtol=0.06)


def test_held_out_piles_fall_inside_the_emulators_intervals_as_often_as_stated():
    X, Y = _piles(200, 3)
    v = validate(X, Y, ["friction_pp", "rolling_friction_pp"], LO, HI, OBS, folds=5)
    np.testing.assert_allclose(v["coverage"].sel(level=0.9).values, 0.9, atol=0.07)
    np.testing.assert_allclose(v["coverage"].sel(level=0.5).values, 0.5, atol=0.1)


def test_rank_uniformity_tells_uniform_from_biased_ranks():
    rng = np.random.default_rng(0)
    assert rank_uniformity(rng.integers(0, 100, 400), 99) > 0.01
    assert rank_uniformity(np.clip(rng.normal(50, 8, 400).round(), 0, 99), 99) < 1e-6


def _grid_method(emulator, shrink=1.0, calls=None):
    """The exact posterior of the emulator's own model on a grid (uniform prior over the box); ``shrink`` < 1
    makes it over-confident (draws pulled towards the mode)."""
    g = [np.linspace(lo, hi, 61) for lo, hi in zip(emulator.lower, emulator.upper)]
    G = np.array(np.meshgrid(*g, indexing="ij")).reshape(2, -1).T
    Ci = np.linalg.inv(emulator.cov)

    def method(em, lab, budget, seed, workdir):
        if calls is not None:
            calls.append(seed)
        r = lab.values[None] - em.mean(G)[:, None]
        logp = -0.5 * np.einsum("gpi,ij,gpj->g", r, Ci, r)
        w = np.exp(logp - logp.max())
        rng = np.random.default_rng(seed)
        idx = rng.choice(len(G), 2000, p=w / w.sum())
        cell = (emulator.upper - emulator.lower) / 60
        d = G[idx] + (rng.random((2000, 2)) - 0.5) * cell
        mode = G[np.argmax(w)]
        d = mode + shrink * (d - mode)
        return MethodResult(d, np.median(d, 0), budget, 0.0, [(budget, np.median(d, 0))])

    return method


def test_an_exact_posterior_is_calibrated_and_an_over_confident_one_is_caught(emulator, tmp_path):
    good = run_sbc(_grid_method(emulator), emulator, tmp_path / "good", n_truths=150, n_lab=3, budget=1,
                   progress=False)
    t = coverage_table(good)
    assert np.all(np.abs(t["cover_90"] - 0.9) < 0.08), t
    assert np.all(t["rank_p"] > 0.001), t
    bad = run_sbc(_grid_method(emulator, shrink=0.3), emulator, tmp_path / "bad", n_truths=150, n_lab=3, budget=1,
                  progress=False)
    tb = coverage_table(bad)
    assert np.all(tb["cover_90"] < 0.7), tb
    assert np.all(tb["rank_p"] < 1e-4), tb


def test_a_killed_sbc_resumes_with_the_missing_truths_only(emulator, tmp_path):
    calls = []
    first = run_sbc(_grid_method(emulator, calls=calls), emulator, tmp_path, n_truths=4, n_lab=3, budget=1,
                    progress=False)
    again = run_sbc(_grid_method(emulator, calls=calls), emulator, tmp_path, n_truths=7, n_lab=3, budget=1,
                    progress=False)
    assert len(calls) == 7 and first.sizes["truth"] == 4 and again["truth"].values.tolist() == list(range(7))
    np.testing.assert_array_equal(first["truth_value"].values, again["truth_value"].values[:4])


def test_truths_on_dask_workers_give_the_rows_of_a_serial_run(emulator, tmp_path):
    """Each truth is seeded by its index alone: two workers, finishing in any order, write the serial store."""
    import sys

    import cloudpickle
    from distributed import Client, LocalCluster

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the grid method runs in the workers
    serial = run_sbc(_grid_method(emulator), emulator, tmp_path / "serial", n_truths=6, n_lab=3, budget=1,
                     progress=False)
    half = run_sbc(_grid_method(emulator), emulator, tmp_path / "dask", n_truths=2, n_lab=3, budget=1,
                   progress=False)  # a resumed store: the workers take only the missing truths
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        par = run_sbc(_grid_method(emulator), emulator, tmp_path / "dask", n_truths=6, n_lab=3, budget=1,
                      progress=False, client=client)
    assert half.sizes["truth"] == 2 and par["truth"].values.tolist() == list(range(6))
    for v in ("truth_value", "rank", "error", "in_90", "hdi_width"):
        np.testing.assert_array_equal(par[v].values, serial[v].values, err_msg=v)


def test_the_emulated_simulator_gives_the_same_pile_for_the_same_run(emulator):
    import pandas as pd

    sim = EmulatedSimulator(emulator, seed=4, cpu_seconds_per_pile=90.0)
    plan = pd.DataFrame({"run": [0, 1], "batch": [0, 0], "friction_pp": [0.4, 0.5], "rolling_friction_pp": [0.1] * 2})
    a, b = sim(plan), sim(plan.iloc[::-1].reset_index(drop=True))
    np.testing.assert_array_equal(a["repose_angle"].sel(run=1).values, b["repose_angle"].sel(run=1).values)
    assert float(a["cpu_seconds"].sum()) == 180.0


def test_demcal_fits_loop_runs_on_the_emulator(emulator, tmp_path):
    from inference.fit.loop import QUICK_SAMPLER
    from inference.sbc import fit_method

    m = fit_method(batch=2, loop_sampler=dict(QUICK_SAMPLER), final_sampler=dict(QUICK_SAMPLER),
                   cpu_seconds_per_pile=90.0)
    ds = run_sbc(m, emulator, tmp_path, n_truths=1, n_lab=6, budget=8, progress=False)
    assert int(ds["piles"][0]) == 8 and float(ds["cpu_hours"][0]) == pytest.approx(8 * 90 / 3600)
    assert np.all(ds["error"].values < 0.5) and ds["rank"].values.min() >= 0


def test_grainlearning_runs_through_its_own_filter_on_the_emulator(emulator, tmp_path):
    """GrainLearning 2 (installed without its numpy < 2 pin: inference.sbc.methods.GRAINLEARNING_INSTALL)."""
    pytest.importorskip("grainlearning", reason="GrainLearning not installed (pip install --no-deps "
                                                "grainlearning==2.0.5)")
    from inference.sbc.methods import grainlearning_method

    ds = run_sbc(grainlearning_method(num_samples=8, num_iter=3), emulator, tmp_path, n_truths=2, n_lab=6,
                 budget=24, progress=False)
    assert ds["piles"].values.tolist() == [24, 24] or max(ds["piles"].values) <= 24
    assert np.all(ds["rank"].values >= 0) and np.all(ds["error"].values <= 1.0)


def test_acces_runs_its_user_script_on_the_emulator(emulator, tmp_path):
    """ACCES (coexist): one process per pile through its own scheduler, stopped at the budget."""
    pytest.importorskip("coexist", reason="ACCES not installed (pip install coexist==0.3.2)")
    from inference.sbc.methods import acces_method

    ds = run_sbc(acces_method(num_solutions=4), emulator, tmp_path, n_truths=1, n_lab=6, budget=8, progress=False)
    assert int(ds["piles"][0]) == 8
    assert np.all(ds["rank"].values == -1)  # a search spread has no ranks; its intervals are scored
    assert set(np.unique(ds["in_90"].values)) <= {0, 1}


def test_the_budget_to_ten_percent_error_is_read_off_the_median_trace():
    """Two truths whose estimates reach the truth after 8 and 12 piles: the median largest error is <= 0.1 from
    the pile where both are (12); a parameter never within 0.1 is 'not reached' (NaN)."""
    import json

    import xarray as xr

    from studies._common import load_study

    rep = load_study("coverage_report")
    T = np.array([[0.40, 0.10], [0.50, 0.12]])
    span = HI - LO

    def far(t, k):  # 0.3 of the range off in friction_pp, 0.05 k in rolling friction
        return (t + np.array([0.3 * span[0], 0.05 * span[1] * k])).tolist()
    traces = [[[4, far(T[0], 1)], [8, T[0].tolist()], [12, T[0].tolist()]],
              [[4, far(T[1], 1)], [8, far(T[1], 1)], [12, T[1].tolist()]]]
    ds = xr.Dataset({"truth_value": (("truth", "parameter"), T), "piles": ("truth", [12, 12]),
                     "cpu_hours": ("truth", [1.2, 1.2]), "trace": ("truth", [json.dumps(t) for t in traces])},
                    coords={"truth": [0, 1], "parameter": ["friction_pp", "rolling_friction_pp"]},
                    attrs={"lower": json.dumps(LO.tolist()), "upper": json.dumps(HI.tolist())})
    assert rep.budget_to_error(ds) == (12.0, pytest.approx(1.2))
    assert rep.budget_to_error(ds, parameter=1) == (4.0, pytest.approx(0.4))  # within 0.05 from the start
    ds["trace"] = ("truth", [json.dumps([[4, far(t, 1)], [12, far(t, 1)]]) for t in T])
    assert np.isnan(rep.budget_to_error(ds, parameter=0)[0])
