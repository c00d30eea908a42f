"""The lab of ``demcal fit`` (every input kind) and its correlated likelihood, against direct computations."""
from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from scipy.stats import multivariate_normal

from inference.calibration.surrogates import LinearSurrogate
from inference.fit import (CorrelatedGaussianLikelihood, check_observables, default_observables, lab_from_values,
                           estimated_sd_factor, pile_correlation, read_lab)

BLIND_A_LIKE = """pile,repose_angle,repose_angle_left,repose_angle_right,repose_angle_image,repose_angle_silhouette,\
pile_height,pile_base_radius,bulk_density,fill_height,seeds_on_plate,at_rest
0,33.5,33.3,33.7,33.5,33.1,0.0167,0.0279,350.3,0.0310,2000,True
1,32.5,32.4,32.6,33.0,33.4,0.0164,0.0285,350.2,0.0313,2000,True
2,31.6,31.7,31.5,31.8,32.9,0.0159,0.0290,350.9,0.0310,2000,True
3,99.0,99.0,99.0,99.0,99.0,0.0100,0.0100,300.0,0.0300,2000,False
"""


def test_a_csv_lab_gives_means_sds_of_one_pile_and_drops_piles_not_at_rest(tmp_path):
    p = tmp_path / "lab.csv"
    p.write_text(BLIND_A_LIKE)
    lab = read_lab(p)
    assert lab.kind == "csv" and lab.n_piles == 3
    j = lab.observables.index("repose_angle")
    assert lab.mean[j] == pytest.approx(np.mean([33.5, 32.5, 31.6]))
    assert lab.sd[j] == pytest.approx(np.std([33.5, 32.5, 31.6], ddof=1))
    assert any("not at rest" in n for n in lab.notes)
    assert "seeds_on_plate" not in lab.observables  # not an observable of the table
    # the default observables leave out the flanks (their mean is repose_angle: a singular covariance)
    d = default_observables(lab.observables, "jaxdem")
    assert "repose_angle_left" not in d and "bulk_density" in d and "fill_height" in d


def test_a_runs_store_lab_has_every_pile_and_its_preset(tmp_path):
    ds = xr.Dataset({"repose_angle": (("run", "replicate"), [[30.0, 31.0, 29.0]]),
                     "bulk_density": (("run", "replicate"), [[350.0, 352.0, 349.0]]),
                     "at_rest": (("run", "replicate"), [[True, True, True]])},
                    coords={"run": [0], "replicate": [0, 1, 2]},
                    attrs={"source": "jaxdem.scenarios.lifted_cylinder.simulate_repose", "preset": "medium"})
    ds.to_netcdf(tmp_path / "lab.nc")
    lab = read_lab(tmp_path / "lab.nc")
    assert lab.kind == "store" and lab.preset == "medium" and lab.n_piles == 3 and lab.engine == "jaxdem"
    assert lab.mean[lab.observables.index("bulk_density")] == pytest.approx(350.333333)


def test_an_observation_dataset_maps_the_photo_angle_and_needs_a_stated_sd(tmp_path):
    from inference.observations import paper_observations

    paper_observations().to_netcdf(tmp_path / "obs.nc")
    lab = read_lab(tmp_path / "obs.nc")
    assert lab.observables == ("repose_angle_silhouette",) and lab.values is None
    assert lab.mean[0] == pytest.approx(25.34) and lab.n[0] == 10
    with pytest.raises(ValueError, match="--lab-sd repose_angle_silhouette=SD"):
        lab.select(["repose_angle_silhouette"])
    lab1 = lab.select(["repose_angle_silhouette"], {"repose_angle_silhouette": 1.5})
    assert lab1.sd[0] == 1.5 and any("stated" in n for n in lab1.notes)


def test_one_pile_has_no_scatter_unless_stated():
    lab = lab_from_values({"repose_angle": [30.0], "bulk_density": [350.0]}, "one", "csv")
    assert any("one lab pile" in n for n in lab.notes)
    with pytest.raises(ValueError, match="no scatter for 'repose_angle'"):
        lab.select(["repose_angle", "bulk_density"])


def test_observables_are_checked_against_the_table_the_lab_and_the_engine():
    have = ("repose_angle", "discharge_height_50")
    with pytest.raises(ValueError, match="not an observable"):
        check_observables(["angle"], have, "jaxdem")
    with pytest.raises(ValueError, match="cannot be produced by the liggghts engine"):
        check_observables(["discharge_height_50"], have, "liggghts")
    with pytest.raises(ValueError, match="not in the lab"):
        check_observables(["bulk_density"], have, "jaxdem")
    assert check_observables(["discharge_height_50"], have, "jaxdem") == ("discharge_height_50",)


def test_the_correlated_likelihood_is_the_multivariate_normal_of_the_lab_means():
    """S/n + R o s s' (the surrogates' errors correlated as the piles) + diag(discrepancy^2), and with independent
    surrogate errors S/n + diag(s^2 + discrepancy^2): checked point by point against scipy."""
    names, lo, hi = ("a", "b"), np.zeros(2), np.ones(2)
    surs = [LinearSurrogate(names, lo, hi, 30.0, np.array([5.0, 2.0]), sd=0.3),
            LinearSurrogate(names, lo, hi, 350.0, np.array([-10.0, 4.0]), sd=1.0)]
    lab = lab_from_values({"repose_angle": [30.5, 32.0, 31.0, 33.0], "bulk_density": [352.0, 349.0, 351.0, 347.0]},
                          "lab", "csv")
    R = np.array([[1.0, -0.6], [-0.6, 1.0]])
    lik = CorrelatedGaussianLikelihood(surs, lab, R, discrepancy_sds=[0.5, 0.0])
    x = np.array([[0.2, 0.4], [0.7, 0.1], [0.5, 0.9]])
    f = float(estimated_sd_factor(4))  # s.d.s from the lab's 4 piles: widened to the t's 90 % interval
    S = R * np.outer(lab.sd, lab.sd) * f**2 / 4
    own = CorrelatedGaussianLikelihood(surs, lab, R, discrepancy_sds=[0.5, 0.0], surrogate_correlation=False)
    s = np.array([0.3, 1.0])
    for xi, got, got_own in zip(x, lik.loglike(x), own.loglike(x)):
        mu = [30 + 5 * xi[0] + 2 * xi[1], 350 - 10 * xi[0] + 4 * xi[1]]
        C = S + R * np.outer(s, s) + np.diag([0.5**2, 0.0])
        assert got == pytest.approx(multivariate_normal(mu, C).logpdf(lab.mean), rel=1e-10)
        C_own = S + np.diag([0.3**2 + 0.5**2, 1.0**2])
        assert got_own == pytest.approx(multivariate_normal(mu, C_own).logpdf(lab.mean), rel=1e-10)
    # the correlation matters: the same point under independent observables differs
    ind = CorrelatedGaussianLikelihood(surs, lab, np.eye(2), discrepancy_sds=[0.5, 0.0])
    assert not np.allclose(ind.loglike(x), lik.loglike(x))


class _GrowingSd:
    """A surrogate whose s.d. grows along ``a`` (as a GP's away from its piles)."""

    input_units = "natural"
    names, lower, upper = ("a", "b"), np.zeros(2), np.ones(2)

    def __init__(self, base):
        self.base = base

    def mean_sd(self, x):
        x = np.atleast_2d(x)
        return self.base + 3.0 * x[:, 0], 0.1 + 2.0 * x[:, 0]


def test_the_implausibility_form_keeps_the_distance_and_drops_the_surrogates_log_determinant():
    """History matching's form: r' C(x)^-1 r with C(x) as the density's, the log-determinant of the lab's and the
    discrepancy's covariance only; so where the surrogates are unsure the density is penalised, this form is not."""
    lab = lab_from_values({"repose_angle": [30.5, 32.0, 31.0, 33.0], "bulk_density": [352.0, 349.0, 351.0, 347.0]},
                          "lab", "csv")
    R = np.array([[1.0, -0.6], [-0.6, 1.0]])
    surs = [_GrowingSd(30.0), _GrowingSd(349.0)]
    dens = CorrelatedGaussianLikelihood(surs, lab, R, discrepancy_sds=[0.5, 0.0])
    imp = CorrelatedGaussianLikelihood(surs, lab, R, discrepancy_sds=[0.5, 0.0], form="implausibility")
    x = np.array([[0.1, 0.4], [0.5, 0.1], [0.9, 0.9]])
    f = float(estimated_sd_factor(4))
    S = R * np.outer(lab.sd, lab.sd) * f**2 / 4 + np.diag([0.5**2, 0.0])
    for xi, got_d, got_i in zip(x, dens.loglike(x), imp.loglike(x)):
        mu = np.array([30.0, 349.0]) + 3.0 * xi[0]
        s = np.full(2, 0.1 + 2.0 * xi[0])
        C = S + R * np.outer(s, s)
        r = lab.mean - mu
        assert got_d == pytest.approx(multivariate_normal(mu, C).logpdf(lab.mean), rel=1e-10)
        want = -0.5 * (r @ np.linalg.solve(C, r) + np.linalg.slogdet(S)[1] + 2 * np.log(2 * np.pi))
        assert got_i == pytest.approx(want, rel=1e-10)
    # the density falls where the surrogates' s.d. grows faster than the implausibility form does
    assert np.all(np.diff(dens.loglike(x) - imp.loglike(x)) < 0)
    assert "implausibility" in imp.describe()["form"]
    with pytest.raises(ValueError, match="likelihood form 'student' is not known: allowed gaussian, implausibility"):
        CorrelatedGaussianLikelihood(surs, lab, R, form="student")


def test_a_lab_mean_whose_sd_comes_from_its_own_piles_gets_a_90_percent_interval_that_covers_90_percent():
    """Issue #38: with the plug-in s.d. of 6 piles the fit under-covered.  Over 20000 labs of n piles from N(0, 1),
    mean +- 1.645 x (widened s.e.) covers the truth 90 % of the time for every n; unwidened it does not; a stated
    s.d. is not widened."""
    rng = np.random.default_rng(3)
    for n in (2, 3, 6, 12):
        y = rng.standard_normal((20000, n))
        se = y.std(1, ddof=1) / np.sqrt(n)
        z = np.abs(y.mean(1)) / se
        assert np.mean(z <= 1.6449 * float(estimated_sd_factor(n))) == pytest.approx(0.90, abs=0.007)
        assert np.mean(z <= 1.6449) < 0.885
    assert float(estimated_sd_factor(1)) == 1.0 and float(estimated_sd_factor(10**6)) == pytest.approx(1.0, abs=1e-5)
    names, lo, hi = ("a",), np.zeros(1), np.ones(1)
    sur = [LinearSurrogate(names, lo, hi, 30.0, np.array([5.0]), sd=0.0)]
    lab = lab_from_values({"repose_angle": [30.5, 32.0, 31.0, 33.0, 30.0, 31.5]}, "lab", "csv")
    se2 = lab.sd[0] ** 2 / 6
    assert CorrelatedGaussianLikelihood(sur, lab, np.eye(1)).mean_covariance[0, 0] == pytest.approx(
        se2 * float(estimated_sd_factor(6)) ** 2)
    stated = lab.select(["repose_angle"], {"repose_angle": 1.0})
    assert stated.stated == ("repose_angle",)
    assert CorrelatedGaussianLikelihood(sur, stated, np.eye(1)).mean_covariance[0, 0] == pytest.approx(1.0 / 6)
    assert CorrelatedGaussianLikelihood(sur, lab, np.eye(1), sd_uncertainty=False).mean_covariance[0, 0] == \
        pytest.approx(se2)


def test_pile_correlation_recovers_a_strong_correlation_and_stays_positive_definite():
    rng = np.random.default_rng(0)
    C = np.array([[1.0, 0.9, 0.0], [0.9, 1.0, 0.0], [0.0, 0.0, 1.0]])
    z = rng.multivariate_normal(np.zeros(3), C, 200)
    R, n = pile_correlation(z[:100], z[100:])
    assert n == 200 and R[0, 1] == pytest.approx(0.9, abs=0.06) and abs(R[0, 2]) < 0.15
    R2, _ = pile_correlation(z[:2])  # too few rows: the identity
    assert np.allclose(R2, np.eye(3))
    R3, _ = pile_correlation(z[:4])  # fewer rows than needed for a full-rank sample covariance: still PD
    assert np.all(np.linalg.eigvalsh(R3) > 0)


def _cone_pile():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "repose" / "conftest.py"
    spec = importlib.util.spec_from_file_location("repose_conftest", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.cone_pile


def test_a_folder_of_pile_files_is_measured_with_the_presets_own_measurement(tmp_path):
    cone_pile = _cone_pile()
    folder = tmp_path / "piles"
    folder.mkdir()
    for i, angle in enumerate((28.0, 32.0)):
        pos, rad = cone_pile(angle, base_radius=15e-3, seed=i)
        with open(folder / f"pile{i}.csv", "w") as f:
            f.write("x,y,z,radius\n" + "".join(f"{p[0]:.9g},{p[1]:.9g},{p[2]:.9g},{r:.9g}\n" for p, r in zip(pos, rad)))
    lab = read_lab(folder, preset="tiny")
    assert lab.kind == "piles" and lab.n_piles == 2 and lab.preset == "tiny"
    j = lab.observables.index("repose_angle")
    assert lab.values[:, j] == pytest.approx([28.0, 32.0], abs=1.5)
    assert "bulk_density" not in lab.observables  # a final pile cannot give it
