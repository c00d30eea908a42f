"""The loop of ``demcal fit`` on the analytic stand-in (tests/fit/standin.py): a known truth recovered inside its
HDI, the stopping rule, and a kill -9 resumed with every finished pile simulated once."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from inference.fit import CampaignSimulator, FitSettings, lab_from_values, run_fit, write_outputs
from inference.fit.loop import QUICK_SAMPLER, is_stable
from surrogate.coding import Factor

sys.path.insert(0, str(Path(__file__).parent))
import standin  # noqa: E402

FACTORS = [Factor("friction_pw", 0.28, 0.38), Factor("friction_pp", 0.30, 0.60),
           Factor("rolling_friction_pp", 0.05, 0.17)]
TRUTH = {"friction_pw": 0.345, "friction_pp": 0.40, "rolling_friction_pp": 0.13}
OBS = ("repose_angle", "repose_angle_silhouette", "bulk_density", "pile_height")
HERE = Path(__file__).parent


@pytest.fixture
def registered(monkeypatch):
    from jaxdem.scenarios import REGISTRY

    monkeypatch.setitem(REGISTRY, standin.NAME, standin.SCENARIO)


def test_a_known_truth_lies_inside_every_hdi_of_the_stand_in(registered, tmp_path):
    lab = lab_from_values(standin.lab_piles(TRUTH, n=6), "stand-in lab", "csv").select(OBS)
    # 24 piles: at 18 the rolling friction's HDI was 0.83 of its range on scikit-learn 1.9 / scipy 1.17 (0.29 at 24)
    st = FitSettings(FACTORS, OBS, budget=24, batch=3, seed=3, loop_sampler=dict(QUICK_SAMPLER),
                     final_sampler=dict(QUICK_SAMPLER, max_steps=1500, tau_factor=20.0))
    sim = CampaignSimulator(tmp_path / "runs.nc", FACTORS, scenario=standin.NAME)
    res = run_fit(sim, lab, st, tmp_path, progress=False)
    s = write_outputs(res, lab, tmp_path, engine="jaxdem", preset="standin", config={}, references={"truth": TRUTH})
    for n, t in TRUTH.items():
        lo, hi = s["parameters"][n]["hdi_94"]
        assert lo <= t <= hi, (n, t, lo, hi)
    # the stand-in makes the three frictions identifiable: every HDI is well inside its range
    assert all(np.diff(p["hdi_94"])[0] < 0.8 * np.diff(p["prior_range"])[0] for p in s["parameters"].values())
    assert s["piles"] == len(res.plan) <= 24 and s["stopped_by"] in ("stable", "budget")
    assert set(s) >= {"engine", "preset", "config", "observables", "piles", "cpu_hours", "converged", "parameters"}
    for f in ("posterior.nc", "summary.json", "report.md", "corner.png", "hdi_history.png", "predictive.png"):
        assert (tmp_path / f).stat().st_size > 0
    import arviz as az

    idata = az.from_netcdf(tmp_path / "posterior.nc")
    assert set(idata.posterior.data_vars) == set(TRUTH) and set(OBS) <= set(idata.posterior_predictive.data_vars)


def _row(w, m):
    return {"hdi_width": list(w), "median": list(m)}


def test_the_posterior_is_stable_only_after_patience_quiet_iterations():
    rows = [_row([1.0, 1.0], [0.0, 0.0]), _row([0.95, 1.02], [0.1, 0.0]), _row([0.93, 1.0], [0.12, 0.05])]
    assert is_stable(rows, 0.1, 2)
    assert not is_stable(rows, 0.1, 3)  # too few rows
    assert not is_stable(rows[:2] + [_row([0.7, 1.0], [0.1, 0.0])], 0.1, 2)  # a width shrank by 26 %
    assert not is_stable(rows[:2] + [_row([0.95, 1.0], [0.5, 0.0])], 0.1, 2)  # the median moved 0.4 widths


def _fit_command(out: Path, budget: int) -> list:
    code = ("import sys; sys.path.insert(0, %r); import standin; standin.register(); "
            "from inference.cli import main; sys.exit(main(sys.argv[1:]))" % str(HERE))
    return [sys.executable, "-c", code, "fit", "--scenario", standin.NAME, "--preset", "standin",
            "--lab", str(out.parent / "lab.csv"), "--factor", "friction_pw:0.28:0.38", "--factor",
            "friction_pp:0.30:0.60", "--budget", str(budget), "--batch", "2", "--initial", "4",
            "--sampler", "quick", "--out", str(out), "--quiet", "--json"]


def test_a_fit_killed_with_sigkill_resumes_with_every_finished_pile_simulated_once(tmp_path):
    import pandas as pd

    piles = standin.lab_piles(TRUTH, n=4)
    pd.DataFrame({q: piles[q] for q in ("repose_angle", "bulk_density")}).to_csv(tmp_path / "lab.csv", index=False)
    out, log = tmp_path / "fit", tmp_path / "simulated.txt"
    env = {**os.environ, "STANDIN_LOG": str(log), "STANDIN_SLEEP": "1.5", "PYTHONPATH": str(HERE.parents[1])}
    proc = subprocess.Popen(_fit_command(out, 10), env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    store = out / "runs.nc"
    t0 = time.time()
    while time.time() - t0 < 240:  # wait for the second batch to be stored, then kill -9 mid-loop
        if store.exists():
            with xr.open_dataset(store) as ds:
                if ds.sizes["run"] >= 6:
                    break
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    with xr.open_dataset(store) as ds:
        done = set(ds["run"].values.tolist())
    assert len(done) >= 6 and not (out / "summary.json").exists()
    r = subprocess.run(_fit_command(out, 10), env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads(r.stdout)
    assert s["piles"] == 10
    counts: dict = {}
    for line in log.read_text().splitlines():
        counts[int(line.split()[0])] = counts.get(int(line.split()[0]), 0) + 1
    assert all(counts[k] == 1 for k in done), counts  # a finished pile is never simulated again
    assert set(counts) == set(range(10)) and max(counts.values()) <= 2  # a pile in flight at the kill: redone once
    with xr.open_dataset(store) as ds:
        assert sorted(ds["run"].values.tolist()) == list(range(10))


class _Draws:
    """A posterior stand-in: draws and their log densities."""

    def __init__(self, samples, logp):
        self.samples, self.log_prob_samples = samples, logp


def test_posterior_mass_no_pile_supports_gets_a_pile():
    from inference.fit.loop import unsupported_mode

    rng = np.random.default_rng(0)
    lo, hi = np.zeros(2), np.ones(2)
    main = rng.normal([0.3, 0.4], 0.02, (970, 2))
    corner = rng.normal([0.95, 0.95], 0.01, (30, 2))
    piles = (np.array([[0.3, 0.4], [0.32, 0.38], [0.1, 0.9]]) - 0.5) * 2  # coded; none near the corner
    logp = np.r_[np.zeros(970), np.linspace(-3, -1, 30)]
    got = unsupported_mode(_Draws(np.vstack([main, corner]), logp), piles, lo, hi)
    np.testing.assert_allclose(got, (corner[-1] - 0.5) * 2)  # the corner's most probable draw
    assert unsupported_mode(_Draws(main, np.zeros(970)), piles, lo, hi) is None  # every draw near a pile
    assert unsupported_mode(_Draws(np.vstack([main, corner[:5]]), logp[:975]), piles, lo, hi) is None  # 0.5 %


def test_a_failed_pile_is_recorded_once_and_the_fit_goes_on_without_it(registered, tmp_path, monkeypatch):
    """A pile that fails (unstable, or LIGGGHTS past its time limit) is written to failed_runs.json, read as
    unmeasured (no surrogate uses it) and never tried again by a resumed fit; the other piles are used."""
    monkeypatch.setenv("STANDIN_FAIL_ABOVE", "0.55")
    monkeypatch.setenv("STANDIN_LOG", str(tmp_path / "log"))
    lab = lab_from_values(standin.lab_piles(TRUTH, n=6), "stand-in lab", "csv").select(OBS)
    st = FitSettings(FACTORS, OBS, budget=15, batch=3, seed=3, loop_sampler=dict(QUICK_SAMPLER),
                     final_sampler=dict(QUICK_SAMPLER))
    sim = CampaignSimulator(tmp_path / "runs.nc", FACTORS, scenario=standin.NAME)
    res = run_fit(sim, lab, st, tmp_path / "fit", progress=False)
    failed = sim.failed_runs()
    bad = res.plan.loc[res.plan["friction_pp"] > 0.55, "run"].tolist()
    assert bad and sorted(failed) == sorted(bad)
    assert np.isnan(res.Y[res.plan["run"].isin(bad).to_numpy()]).all()
    assert np.isfinite(res.Y[~res.plan["run"].isin(bad).to_numpy()]).all() and len(res.plan) == 15
    simulated = (tmp_path / "log").read_text().split()[::2]
    again = run_fit(CampaignSimulator(tmp_path / "runs.nc", FACTORS, scenario=standin.NAME), lab, st,
                    tmp_path / "fit", progress=False)
    assert (tmp_path / "log").read_text().split()[::2] == simulated  # nothing simulated or retried
    np.testing.assert_array_equal(again.X, res.X)
    s = write_outputs(again, lab, tmp_path, engine="jaxdem", preset="standin", config={})  # beside failed_runs.json
    assert sorted(map(int, s["failed_piles"])) == sorted(bad) and "failed and were left out" in \
        (tmp_path / "report.md").read_text()


def test_an_unknown_likelihood_form_is_refused_naming_the_allowed():
    with pytest.raises(ValueError, match="likelihood 'student' is not known: allowed gaussian, implausibility"):
        FitSettings(FACTORS, OBS, budget=24, likelihood="student")
    assert "likelihood" not in FitSettings(FACTORS, OBS, budget=24, likelihood="implausibility").identity()
