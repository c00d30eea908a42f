"""The virtual calibration lab (inference.virtual) and the study studies/virtual_calibration.py.

Fast unit tests of the pieces, and one run of the whole chain in ``--quick`` mode (tiny preset, machinery
only: its numbers mean nothing), followed by a ``--report-only`` replay that must reproduce the same
summary from the stores without simulating anything (the resume path)."""
import json
import math
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from inference.virtual import lab as L
from studies._common import load_study

ROOT = Path(__file__).resolve().parents[2]


def test_default_truth_is_paper_optimum_and_pb_centre():
    from surrogate.paper_data import pb_levels_used

    t = L.default_truth()
    lv = pb_levels_used()
    for n in ("poisson_ratio", "density", "restitution_pp", "restitution_pw", "rolling_friction_pw"):
        assert t.values[n] == pytest.approx(0.5 * float(lv["low"].sel(factor=n) + lv["high"].sel(factor=n)))
    assert t.values["youngs_modulus"] == pytest.approx(0.5 * (9.88e6 + 49.80e6))  # MPa -> Pa
    assert (t.values["friction_pw"], t.values["friction_pp"], t.values["rolling_friction_pp"]) == (0.310, 0.424, 0.085)
    t2 = L.default_truth({"friction_pp": 0.5})
    assert t2.values["friction_pp"] == 0.5 and "friction_pp=0.5" in t2.how
    with pytest.raises(ValueError, match="unknown parameter"):
        L.default_truth({"nope": 1.0})
    with pytest.raises(ValueError, match="out of range"):
        L.default_truth({"restitution_pp": 1.5})


def test_draw_truths_inside_box_and_seeded():
    ts = L.draw_truths(4, seed=3)
    assert ts[0].values == L.default_truth().values
    box = {f.name: f for f in L.pb_factors()}
    centre = L.pb_centre()
    for t in ts[1:]:
        for n, v in t.values.items():
            if n in L.BAYES_FACTORS:
                assert box[n].low <= v <= box[n].high
            else:
                assert v == centre[n]
    assert len({tuple(t.vector(L.BAYES_FACTORS)) for t in ts}) == 4
    assert [t.values for t in L.draw_truths(4, seed=3)] == [t.values for t in ts]
    assert L.draw_truths(4, seed=4)[1].values != ts[1].values


def test_stage_packing_seeds_never_shared():
    from jaxdem.scenarios.lifted_cylinder import packing_seeds

    seeds = StageSeeds = L.StageSeeds(base=0)
    used = []
    for t in range(3):
        for kind in StageSeeds.BLOCKS:
            used += packing_seeds(np.arange(0, 1000, 37), 6, seed=seeds.seed(kind, t), packing="per_run")
    assert len(used) == len(set(used))
    with pytest.raises(ValueError):
        seeds.seed("nope")


def test_settled_bulk_density_from_sphere_radii():
    from jaxdem.physics import shapes

    t = shapes.green_onion_seed()
    rng = np.random.default_rng(0)
    scales = np.array([[0.9, 1.0, 1.1], [1.05, 0.95, 1.0]])  # (replicate, seed)
    radii = np.stack([np.concatenate([t.radii * s for s in row]) for row in scales])  # (replicate, sphere)
    radii = radii[:, rng.permutation(radii.shape[1])]  # sphere order does not matter
    D, h, rho = 0.01, np.array([0.012, 0.015]), 1085.0
    ds = xr.Dataset({"sphere_radius": (("run", "replicate", "sphere"), radii[None].astype(np.float32)),
                     "fill_height": (("run", "replicate"), h[None]), "density": ("run", [rho])},
                    attrs={"config": json.dumps({"cylinder_diameter": D, "template": "green_onion_seed"})})
    got = L.settled_bulk_density(ds).values[0]
    want = rho * t.volume * (scales**3).sum(1) / (math.pi * D**2 / 4 * h)
    np.testing.assert_allclose(got, want, rtol=1e-5)
    assert L.settled_bulk_density(ds).attrs["units"] == "kg m-3"
    assert L.settled_bulk_density(ds).attrs["fill_height_used"] == "fill_height"
    # the levelled fill height is used where every pile has it, else the highest-seed top for all
    level = h - 0.001
    ds["fill_level"] = (("run", "replicate"), level[None])
    np.testing.assert_allclose(L.settled_bulk_density(ds).values[0], want * h / level, rtol=1e-5)
    assert L.settled_bulk_density(ds).attrs["fill_height_used"] == "fill_level"
    np.testing.assert_allclose(L.settled_bulk_density(ds, height="top").values[0], want, rtol=1e-5)
    ds["fill_level"][0, 1] = np.nan
    np.testing.assert_allclose(L.settled_bulk_density(ds).values[0], want, rtol=1e-5)
    with pytest.raises(ValueError, match="height"):
        L.settled_bulk_density(ds, height="median")


def test_bbd_widths_are_the_papers():
    from inference.virtual.classical import bbd_relative_widths

    # Table 5 ranges 0.30-0.34, 0.36-0.48, 0.074-0.122 over the PB ranges 0.28-0.38, 0.30-0.60, 0.05-0.17
    w = bbd_relative_widths()
    assert w == pytest.approx({"friction_pw": 0.04 / 0.10, "friction_pp": 0.12 / 0.30,
                               "rolling_friction_pp": 0.048 / 0.12})


def test_design_frame():
    df = L.design_frame([[0.3, 0.4]], ("friction_pw", "friction_pp"), L.pb_centre(), run_offset=7)
    assert list(df.columns) == ["run", *L.PARAMETER_NAMES]
    assert df["run"].tolist() == [7] and df["friction_pp"].iloc[0] == 0.4
    assert df["density"].iloc[0] == L.pb_centre()["density"]


def test_joint_calibration_narrows_a_ridge():
    """y1 = a + b pins a + b only (a ridge); y2 = a - b adds the other direction."""
    from inference.calibration import LinearSurrogate, calibrate
    from inference.virtual.joint import calibrate_joint

    names, lo, hi = ("a", "b"), np.zeros(2), np.ones(2)
    s1 = LinearSurrogate(names, lo, hi, 0.0, np.array([1.0, 1.0]))
    s2 = LinearSurrogate(names, lo, hi, 0.0, np.array([1.0, -1.0]))
    kw = dict(n_ensembles=2, n_walkers=16, max_steps=3000, seed=1)
    one = calibrate(s1, 1.0, obs_variance=0.02**2, simulation_variance=0.0, **kw)
    both = calibrate_joint([s1, s2], [1.0, 0.2], [0.02**2, 0.02**2], responses=["y1", "y2"], **kw)
    np.testing.assert_allclose(both.samples.mean(0), [0.6, 0.4], atol=0.02)
    assert both.samples.std(0).max() < 0.03 < one.samples.std(0).min()
    x = np.array([[0.5, 0.3], [0.2, 0.9]])
    np.testing.assert_allclose(both.likelihood.loglike(x), sum(c.loglike(x) for c in both.likelihood.components))
    assert set(both.idata.posterior_predictive.data_vars) >= {"y1", "y2"}
    assert both.map == pytest.approx([0.6, 0.4], abs=0.01)


def _study():
    return load_study("virtual_calibration")


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("virtual_quick")
    mod = _study()
    assert mod.main(["--quick", "--out", str(out)]) == 0
    return mod, out


def test_quick_chain_writes_every_stage(quick_run):
    mod, out = quick_run
    t = out / "truth_00"
    for name in ("lab", "classical_pb_design", "classical_pb_runs", "classical_pb_screening", "classical_ascent",
                 "classical_bbd_design", "classical_bbd_runs", "classical_rsm", "classical_solution_set",
                 "classical_verification", "bayes_runs", "bayes_history", "bayes_ppc_angle",
                 "bayes_ppc_angle_density", "bayes_posterior_angle", "bayes_posterior_angle_density", "summary"):
        assert (t / f"{name}.nc").exists(), name
    for png in ("corner", "ascent", "active_history", "check_angle", "check_density"):
        assert (t / f"{png}.png").stat().st_size > 5000
    with xr.open_dataset(t / "summary.nc") as f:
        s = f.load()
    m = {k: i for i, k in enumerate(s.method.values)}  # positional: label .sel on a str index is unreliable here
    assert list(s.method.values) == list(mod.METHODS) and s.sizes["parameter"] == 9
    # runs used = piles in the stores
    piles = {}
    for p in (t / "dem").glob("*.nc"):
        with xr.open_dataset(p) as d:
            piles[p.stem] = d.sizes["run"] * d.sizes["replicate"]
    classical = sum(v for k, v in piles.items()
                    if k in ("pb", "ascent", "bbd", "verify") or k.startswith("bbd_retry"))  # retries included
    bayes = sum(v for k, v in piles.items() if k.startswith(("bayes_", "ppc_")))  # retries included
    assert int(s.dem_runs[m["classical"]]) == classical
    assert int(s.dem_runs[m["bayes_angle"]]) == bayes
    # the BBD spans the factors the screening carried on (3 -> 17 runs; 4, where a fourth factor's p falls
    # under 0.05 on another library build, -> 29)
    from inference.virtual.classical import expected_classical_runs

    k = int(s.calibrated[m["classical"]].values.sum())
    assert piles["pb"] == 15 and 1 <= piles["ascent"] <= 6
    assert piles["bbd"] == expected_classical_runs(1, 1, k)["box_behnken"], (piles["bbd"], k)
    # the Bayesian posteriors calibrate S5-S7 only; the classical one what its screening carried on
    assert s.calibrated[m["bayes_angle"]].values.sum() == 3
    assert s.calibrated[m["classical"]].values.sum() >= 3
    assert np.isfinite(s.simulated_angle_at_estimate.values).all()
    with xr.open_dataset(t / "lab.nc") as f:
        lab = f.load()
    assert lab.sizes["replicate"] == 3 and np.isfinite(float(lab.bulk_density_mean))
    assert 20 < float(lab.bulk_density_mean) < 1085  # below the particle density: a loose fill
    rep = (out / "report.md").read_text()
    for key in ("## truth_00", "### Classical procedure", "### Bayesian procedure", "posterior predictive check",
                "machinery check only", "Expected DEM piles"):
        assert key in rep


def test_quick_report_only_replays_without_simulating(quick_run):
    mod, out = quick_run
    t = out / "truth_00"
    stores = sorted((t / "dem").glob("*.nc"))
    mtimes = [p.stat().st_mtime_ns for p in stores]
    with xr.open_dataset(t / "summary.nc") as f:
        before = f.load()
    assert mod.main(["--quick", "--out", str(out), "--report-only"]) == 0
    assert [p.stat().st_mtime_ns for p in stores] == mtimes  # nothing simulated, nothing rewritten
    with xr.open_dataset(t / "summary.nc") as f:
        after = f.load()
    for v in ("estimate", "uncertainty_low", "uncertainty_high", "dem_runs", "simulated_angle_at_estimate"):
        np.testing.assert_allclose(after[v].values, before[v].values, rtol=1e-12, equal_nan=True)


def test_report_only_on_empty_folder_reports_missing(tmp_path):
    mod = _study()
    assert mod.main(["--quick", "--out", str(tmp_path), "--report-only"]) == 0
    assert "incomplete" in (tmp_path / "report.md").read_text()


def test_runner_cuts_each_stage_batch_over_the_workers(tmp_path):
    """batch_size piles per stage batch = batch_size // replicates points, shared out over the workers."""
    one, two = L.DemRunner(tmp_path, batch_size=8), L.DemRunner(tmp_path, batch_size=8, workers=2)
    assert [one.campaign_batch(r) for r in (1, 2, 3, 6, 9)] == [8, 4, 2, 1, 1]
    assert [two.campaign_batch(r) for r in (1, 2, 3, 6, 9)] == [4, 2, 1, 1, 1]
    with pytest.raises(ValueError, match="workers"):
        L.DemRunner(tmp_path, workers=0)


@pytest.mark.parametrize("argv, word", [(["--workers", "0"], "--workers 0"),
                                        (["--truth", "friction_pp"], "NAME=VALUE")])
def test_bad_study_arguments_one_line_exit_2_nothing_written(tmp_path, capsys, argv, word):
    out = tmp_path / "out"
    assert _study().main(["--quick", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and word in err and len(err.splitlines()) == 1
    assert not out.exists()
