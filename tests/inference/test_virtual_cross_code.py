"""The cross-code virtual calibration (issue #21): the lab's piles from LIGGGHTS, the calibration in jaxdem, and
the posteriors without and with a model-discrepancy term.

Fast: the discrepancy marginalisation (s_delta = 0 is the no-discrepancy posterior bit for bit; the width grows
with s_delta as the analytic marginal says), the s_delta rule on a synthetic twin measurement and on the stored
one, the refusals of ``--lab-engine liggghts`` (one line, exit 2, nothing written).  With LIGGGHTS: the lab of
two tiny piles in its own resumable store.  Slow: the whole study on ``tiny`` (``--quick``) with a LIGGGHTS lab.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from inference.calibration import GaussianLikelihood, LinearSurrogate, calibrate
from inference.virtual import discrepancy as D
from inference.virtual import lab as L
from inference.virtual.joint import calibrate_joint
from studies._common import load_study

ROOT = Path(__file__).resolve().parents[2]
REAL = shutil.which("liggghts")
needs_liggghts = pytest.mark.skipif(REAL is None, reason="LIGGGHTS not installed: apt-get install -y liggghts")
SAMPLER = dict(n_ensembles=2, n_walkers=16, max_steps=3000, n_predictive=200, seed=3)


def _study():
    return load_study("virtual_calibration")


# ---- the discrepancy term ----------------------------------------------------------------------------

def test_zero_discrepancy_reproduces_the_posterior_exactly():
    names, lo, hi = ("a", "b"), np.zeros(2), np.ones(2)
    s1 = LinearSurrogate(names, lo, hi, 0.0, np.array([1.0, 0.5]))
    s2 = LinearSurrogate(names, lo, hi, 0.0, np.array([0.5, -1.0]))
    kw = dict(n_ensembles=2, n_walkers=8, max_steps=100, check_every=50, min_steps=50, n_predictive=100, seed=1)
    a = calibrate(s1, 0.6, obs_variance=0.1**2, simulation_variance=0.0, **kw)
    b = calibrate(s1, 0.6, obs_variance=0.1**2, simulation_variance=0.0, discrepancy_sd=0.0, **kw)
    assert np.array_equal(a.samples, b.samples) and np.array_equal(a.map, b.map)
    j0 = calibrate_joint([s1, s2], [0.6, 0.1], [0.1**2, 0.1**2], **kw)
    j1 = calibrate_joint([s1, s2], [0.6, 0.1], [0.1**2, 0.1**2], discrepancy_sds=[0.0, 0.0], **kw)
    assert np.array_equal(j0.samples, j1.samples)
    assert a.likelihood.describe()["discrepancy_variance"] == 0.0
    # a positive s.d. changes the likelihood and so the chains
    c = calibrate(s1, 0.6, obs_variance=0.1**2, simulation_variance=0.0, discrepancy_sd=0.05, **kw)
    assert not np.array_equal(a.samples, c.samples)


def test_discrepancy_is_the_bias_marginalised_analytically():
    """log N(y; mu, v + s^2) == log of the integral over delta of N(y; mu + delta, v) N(delta; 0, s^2)."""
    from scipy import integrate, stats

    sur = LinearSurrogate(("a",), np.zeros(1), np.ones(1), 0.0, np.array([1.0]))
    v, s, y = 0.03**2, 0.07, 0.55
    lik = GaussianLikelihood(sur, y, v, discrepancy_variance=s**2, include_surrogate_variance=False)
    for mu in (0.3, 0.5, 0.62):
        num, _ = integrate.quad(lambda d: stats.norm.pdf(y, mu + d, np.sqrt(v)) * stats.norm.pdf(d, 0, s),
                                -10 * s, 10 * s, epsabs=1e-13)
        assert float(lik.loglike(np.array([[mu]]))[0]) == pytest.approx(np.log(num), rel=1e-8)
    with pytest.raises(ValueError, match="variances must be >= 0"):
        GaussianLikelihood(sur, y, v, discrepancy_variance=-1.0)
    with pytest.raises(ValueError, match="discrepancy sd"):
        calibrate(sur, y, obs_variance=v, simulation_variance=0.0, discrepancy_sd=float("nan"))


def test_posterior_width_grows_with_the_discrepancy():
    """y = a observed with variance v: the posterior sd of a is sqrt(v + s^2) away from the box edges."""
    sur = LinearSurrogate(("a",), np.zeros(1), np.ones(1), 0.0, np.array([1.0]))
    v = 0.02**2
    sds = []
    for s in (0.0, 0.03, 0.06):
        cal = calibrate(sur, 0.5, obs_variance=v, simulation_variance=0.0, discrepancy_sd=s, **SAMPLER)
        assert cal.converged
        sds.append(float(cal.samples[:, 0].std()))
        assert sds[-1] == pytest.approx(np.sqrt(v + s**2), rel=0.08)
        assert cal.likelihood.describe()["discrepancy_variance"] == pytest.approx(s**2)
    assert sds[0] < sds[1] < sds[2]


# ---- the s_delta rule ----------------------------------------------------------------------------------

def _twin(values: dict, density: dict | None = None) -> dict:
    """A twin measurement: setting label -> code -> per-pile angles (and densities)."""
    piles = {}
    for i, (lab, codes) in enumerate(values.items()):
        for code, v in codes.items():
            for r, x in enumerate(v):
                piles[f"{code}/s{i}_r{r}"] = {"repose_angle_silhouette": x, "repose_angle": x + 1.0}
                if density is not None:
                    piles[f"{code}/s{i}_r{r}"]["bulk_density"] = density[lab][code][r]
    return {"preset": "reduced", "replicates": 3, "settings": {k: {} for k in values}, "piles": piles}


def test_discrepancy_rule_on_a_synthetic_twin(tmp_path):
    rng = np.random.default_rng(5)
    vals = {f"s{k}": {"jaxdem": list(20 + rng.normal(0, 1, 3)), "liggghts": list(21.5 + rng.normal(0, 1.5, 3))}
            for k in range(3)}
    p = tmp_path / "twin.json"
    p.write_text(json.dumps(_twin(vals)))
    d = D.resolve_discrepancy(twin=p)
    diff = np.array([np.mean(v["liggghts"]) - np.mean(v["jaxdem"]) for v in vals.values()])
    se2 = np.array([np.var(v["liggghts"], ddof=1) / 3 + np.var(v["jaxdem"], ddof=1) / 3 for v in vals.values()])
    assert d.sd["repose_angle"] == pytest.approx(np.sqrt(np.mean(diff**2)))
    a = d.details["repose_angle"]
    assert a["quantity"] == L.ANGLE and a["difference"] == pytest.approx(diff)
    assert a["moment_estimate"] == pytest.approx(np.sqrt(max(0.0, np.mean(diff**2) - np.mean(se2))))
    # the density: not measured by this twin -> the angle's relative discrepancy x the lab's mean density
    assert d.how[L.DENSITY] == "assumed" and d.sd[L.DENSITY] is None
    lab = xr.Dataset({"repose_angle_mean": 25.0, "bulk_density_mean": 600.0})
    assert d.for_lab(lab)[L.DENSITY] == pytest.approx(d.sd["repose_angle"] / 25.0 * 600.0)
    # overrides win; a twin with per-pile densities gives the density its own rule
    o = D.resolve_discrepancy(1.5, 20.0, twin=p)
    assert o.for_lab(lab) == {"repose_angle": 1.5, L.DENSITY: 20.0} and o.how["repose_angle"] == "override"
    dens = {k: {"jaxdem": [500.0, 510, 505], "liggghts": [520.0, 530, 525]} for k in vals}
    p.write_text(json.dumps(_twin(vals, dens)))
    assert D.resolve_discrepancy(twin=p).sd[L.DENSITY] == pytest.approx(20.0)
    with pytest.raises(ValueError, match="no twin measurement"):
        D.resolve_discrepancy(twin=tmp_path / "none.json")
    assert D.resolve_discrepancy(2.0, twin=tmp_path / "none.json").sd["repose_angle"] == 2.0


@pytest.mark.skipif(not D.TWIN.exists(), reason=f"no twin measurement at {D.TWIN}")
def test_discrepancy_rule_on_the_stored_twin_measurement():
    d = D.discrepancy_from_twin()
    a = d.details["repose_angle"]
    assert len(a["settings"]) >= 2 and np.isfinite(d.sd["repose_angle"]) and d.sd["repose_angle"] > 0
    assert a["moment_estimate"] <= d.sd["repose_angle"] and "preset" in d.source


# ---- refusals and the lab's own store ------------------------------------------------------------------

@pytest.mark.parametrize("extra, word", [([], "rolling_model=edem"), (["--config", "rolling_model=edem"], "edem"),
                                         (["--config", "rolling_model=epsd"], "rolling_model=cdt"),
                                         (["--config", "rolling_model=cdt", "--liggghts", "/no/such/liggghts"],
                                          "apt-get install -y liggghts"),
                                         (["--config", "rolling_model=cdt", "--twin", "/no/twin.json"],
                                          "--discrepancy-sd")])
def test_lab_engine_refusals_one_line_exit_2_nothing_written(tmp_path, capsys, extra, word):
    out = tmp_path / "out"
    assert _study().main(["--quick", "--lab-engine", "liggghts", "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and word in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_lab_runner_has_its_own_store(tmp_path):
    r = L.DemRunner(tmp_path, workers=2, campaign_kwargs={"client": object()})
    assert L.lab_runner(r, "jaxdem") is r and r.store("lab").name == "lab.nc"
    g = L.lab_runner(r, "liggghts", liggghts="/x/liggghts", liggghts_timeout=None)
    assert g.store("lab").name == "lab_liggghts.nc" and g.store("lab").parent == r.store("lab").parent
    assert g.engine_options == {"liggghts": "/x/liggghts"} and g.campaign_kwargs == {} and g.workers == 1
    assert g.seeds == r.seeds and g.config == r.config


@needs_liggghts
def test_liggghts_lab_in_its_own_resumable_store(tmp_path):
    """Two tiny LIGGGHTS piles of the truth: the lab's store names the engine in its identity, the lab
    Dataset names the engine and version; a second call simulates nothing."""
    mod = _study()
    cfg = {**mod.QUICK_CONFIG, "rolling_model": "cdt"}
    runner = L.DemRunner(tmp_path / "dem", preset="tiny", config=cfg, batch_size=1, packing="shared")
    g = L.lab_runner(runner, "liggghts", liggghts=REAL)
    lab = L.lab_observation(g, L.default_truth(), 2)
    assert lab.attrs["engine"] == "liggghts" and "3.8" in lab.attrs["liggghts_version"]
    assert lab.sizes["replicate"] == 2 and np.isfinite(float(lab.repose_angle_mean))
    assert 0 < float(lab.bulk_density_mean) < 1085
    store = tmp_path / "dem" / "lab_liggghts.nc"
    with xr.open_dataset(store) as f:
        assert json.loads(f.attrs["campaign_config"])["engine"] == "liggghts"
    t = store.stat().st_mtime_ns
    again = L.lab_observation(dataclass_replace(g, simulate=False), L.default_truth(), 2)
    assert store.stat().st_mtime_ns == t
    np.testing.assert_array_equal(again.repose_angle.values, lab.repose_angle.values)


def dataclass_replace(obj, **kw):
    import dataclasses

    return dataclasses.replace(obj, **kw)


# ---- the whole study with a LIGGGHTS lab ---------------------------------------------------------------

@pytest.mark.slow
@needs_liggghts
def test_quick_study_with_a_liggghts_lab(tmp_path):
    """The whole chain on tiny (``--quick``, two LIGGGHTS lab piles): both kinds of posterior, the verdicts."""
    mod = _study()
    out = tmp_path / "vq"
    argv = ["--quick", "--lab-engine", "liggghts", "--config", "rolling_model=cdt", "--lab-replicates", "2",
            "--out", str(out)]
    assert mod.main(argv) == 0
    t = out / "truth_00"
    for name in ("bayes_posterior_angle", "bayes_posterior_angle_density", "bayes_posterior_angle_discrepancy",
                 "bayes_posterior_angle_density_discrepancy", "lab", "summary"):
        assert (t / f"{name}.nc").exists(), name
    assert (t / "dem" / "lab_liggghts.nc").exists() and not (t / "dem" / "lab.nc").exists()
    with xr.open_dataset(t / "summary.nc") as f:
        s = f.load()
    assert list(s.method.values) == list(mod.METHODS + mod.DISCREPANCY_METHODS)
    assert s.attrs["lab_engine"] == "liggghts" and "3.8" in s.attrs["liggghts_version"]
    disc = json.loads(s.attrs["discrepancy"])
    assert float(s.discrepancy_sd_angle) == pytest.approx(disc["sd"]["repose_angle"])
    doc = json.loads((out / "summary.json").read_text())
    assert doc["lab_engine"] == "liggghts" and doc["discrepancy"]["rule"] == D.RULE
    cov = doc["truths"]["truth_00"]["coverage"]
    rep = (out / "report.md").read_text()
    assert "Design (decided before running)" in rep and doc["liggghts_version"] in rep
    for m in mod.METHODS + mod.DISCREPANCY_METHODS:
        line = next(x for x in rep.splitlines() if x.startswith(f"- {mod.METHOD_LABEL[m]}: "))
        assert ("yes, every calibrated parameter" in line) == cov[m]["all_inside"]
    # the discrepancy posteriors' likelihood holds s_delta^2; the ones without hold 0
    with xr.open_dataset(t / "bayes_posterior_angle_discrepancy.nc", group="posterior") as f:
        lik = json.loads(f.attrs["likelihood"])
    assert lik["discrepancy_variance"] == pytest.approx(float(s.discrepancy_sd_angle) ** 2)


def test_classical_retries_unmeasurable_bbd_runs(tmp_path):
    """A BBD run without any measurable pile is simulated again on new packings (its own store), the others not."""
    from inference.virtual import classical as C

    calls = []

    class Fake(L.DemRunner):
        def run(self, stage, kind, design, replicates, plan=None):
            calls.append((stage, kind, self.packing, design["run"].tolist()))
            v = np.full((len(design), replicates), 30.0)
            return xr.Dataset({L.ANGLE: (("run", "replicate"), v),
                               "wall_seconds": ("run", np.ones(len(design)))}, coords={"run": design["run"].values})

    r = Fake(tmp_path, packing="shared")
    pts = np.array([[0.3, 0.4], [0.32, 0.42], [0.34, 0.44]])
    yb, nb = np.array([20.0, np.nan, np.nan]), np.array([2, 0, 0])
    rec = C._Record()
    C._retry_unmeasured(r, pts, ["friction_pw", "friction_pp"], L.pb_centre(), 2, yb, nb, rec)
    assert calls == [("bbd_retry0", "retry", "per_run", [C.RETRY_RUN_OFFSET + 1, C.RETRY_RUN_OFFSET + 2])]
    assert yb.tolist() == [20.0, 30.0, 30.0] and nb.tolist() == [2, 2, 2]
    assert rec.runs == {"box_behnken_retries": 4} and "retry 1" in rec.notes[0]
    calls.clear()
    C._retry_unmeasured(r, pts, ["friction_pw", "friction_pp"], L.pb_centre(), 2, yb, nb, C._Record())
    assert calls == []  # every run measured: nothing simulated
