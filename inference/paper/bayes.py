"""The Bayesian calibration on the paper's Box-Behnken data (Tao et al. 2023, Table 5), beside the
response-surface optimum computed by :func:`surrogate.optimize.optimize_target`.

Assumptions (the paper does not report them; labelled wherever they are used):

* ``ASSUMED_PHOTO_SD_DEG``: sd of ONE photo's repose angle.  The paper gives only the mean of ten
  photos (25.34 deg); 1.0 deg is a typical photo-to-photo scatter of lifted-cylinder piles, so the
  observation's standard error is 1.0 / sqrt(10) = 0.32 deg.  ``studies/bayes_vs_rsm.py`` shows how the
  result changes with it.
* ``ASSUMED_FRICTION_PRIOR_SD``: sd of the informative normal priors centred on the inclined-plane
  friction measurements (0.326 seed-steel, 0.493 seed-seed), which also stands for the gap between a
  tilt-test coefficient and a DEM contact parameter.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from inference.calibration.compare import Comparison, compare_with_optimum
from inference.calibration.likelihood import observation_from_dataset
from inference.calibration.posterior import Calibration, calibrate

__all__ = ["ASSUMED_PHOTO_SD_DEG", "ASSUMED_FRICTION_PRIOR_SD", "PaperProblem", "paper_problem",
           "paper_comparison", "loo_table"]

ASSUMED_PHOTO_SD_DEG = 1.0
ASSUMED_FRICTION_PRIOR_SD = 0.03
FRICTION_MEASURED = ("friction_pw", "friction_pp")


@dataclass
class PaperProblem:
    bbd: xr.Dataset
    factors: list
    gp: object
    rsm: object
    observations: xr.Dataset
    observed: float
    n_photos: int
    photo_sd: float
    optimum: dict
    solution: object
    measured: dict

    def friction_priors(self, sd: float = ASSUMED_FRICTION_PRIOR_SD) -> dict:
        return {n: (self.measured[n], sd) for n in FRICTION_MEASURED}


def paper_problem(photo_sd: float = ASSUMED_PHOTO_SD_DEG, *, kernel: str = "quad+matern52", seed: int = 0,
                  n_restarts: int = 3) -> PaperProblem:
    """BBD data, GP and quadratic RSM fits, observation, and the RSM target optimum (A's optimiser)."""
    from inference.observations.dataset import paper_observations
    from surrogate.gp import fit_gp
    from surrogate.optimize import optimize_target
    from surrogate.paper_data import bbd_factors, load_table5_bbd
    from surrogate.rsm import fit_quadratic_table

    bbd = load_table5_bbd()
    factors = bbd_factors(bbd)
    names = [f.name for f in factors]
    X = np.column_stack([bbd[n].values for n in names])
    y = bbd["repose_angle"].values
    gp = fit_gp(X, y, [f.low for f in factors], [f.high for f in factors], names, kernel=kernel, seed=seed,
                n_restarts=n_restarts, response="repose_angle", units="degree")
    rsm = fit_quadratic_table(bbd, factors, "repose_angle")
    obs = paper_observations()
    o = observation_from_dataset(obs, assumed_sd=photo_sd)
    observed, n, sd = o["observed"], o["n_observations"], o["observation_sd"]
    sol = optimize_target(rsm, observed, seed=seed)
    measured = {nm: float(obs[nm]) for nm in FRICTION_MEASURED if nm in obs}
    return PaperProblem(bbd, factors, gp, rsm, obs, observed, n, sd, sol.best, sol, measured)


def loo_table(gp_kernels=("quad+matern52", "matern52"), seed: int = 0, n_restarts: int = 2) -> xr.Dataset:
    """LOO RMSE on Table 5 of GPs with the given kernels beside the quadratic RSM (PRESS)."""
    from surrogate.gp import fit_gp, loo_cv, quadratic_press
    from surrogate.paper_data import bbd_factors, load_table5_bbd

    bbd = load_table5_bbd()
    factors = bbd_factors(bbd)
    names = [f.name for f in factors]
    X = np.column_stack([bbd[n].values for n in names])
    y = bbd["repose_angle"].values
    rows, labels, cover = [], [], []
    for k in gp_kernels:
        g = fit_gp(X, y, [f.low for f in factors], [f.high for f in factors], names, kernel=k, seed=seed,
                   n_restarts=n_restarts, units="degree")
        l = loo_cv(g, n_restarts=n_restarts)
        rows.append(float(l["rmse"])); labels.append(f"GP {k}"); cover.append(float(l["coverage95"]))
    q = quadratic_press(np.column_stack([f.to_coded(bbd[f.name].values) for f in factors]), y)
    rows.append(float(q["rmse"])); labels.append("quadratic RSM (PRESS)"); cover.append(np.nan)
    sst = float(np.sum((y - y.mean()) ** 2))
    return xr.Dataset({"loo_rmse": ("surrogate", rows, {"units": "degree"}),
                       "pred_r2": ("surrogate", [1 - len(y) * r**2 / sst for r in rows]),
                       "loo_coverage95": ("surrogate", cover)},
                      coords={"surrogate": labels},
                      attrs={"data": "Tao et al. 2023 Table 5 (17 BBD runs)", "seed": seed,
                             "method": "GP: hyper-parameters refitted per left-out run; RSM: PRESS residuals"})


def _fmt_versions(cal: Calibration) -> str:
    a = cal.idata.posterior.attrs
    return f"emcee {a['emcee']}, arviz {a['arviz']}, scikit-learn {a['sklearn']}"


def paper_comparison(out_dir, *, seed: int = 0, photo_sd: float = ASSUMED_PHOTO_SD_DEG,
                     optimum: dict | None = None, paper_optimum: dict | None = None) -> str:
    """Markdown section for ``demcal reproduce``: GP vs RSM LOO, the posterior (GP surrogate, flat prior)
    beside the RSM optimum, and figures/netCDF written into ``out_dir``.

    ``optimum``: the RSM optimum ``{name: value}`` to compare with (e.g. the reproduction's own
    ``res.optimum.best``); default: recomputed with :func:`surrogate.optimize.optimize_target` (same seed).
    ``paper_optimum``: the paper's printed optimum, shown as a reference line only."""
    from inference.calibration import plots

    t0 = time.time()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    prob = paper_problem(photo_sd, seed=seed)
    if optimum is not None:
        prob.optimum = {n: float(optimum[n]) for n in prob.optimum}
    loo = loo_table(gp_kernels=("quad+matern52",), seed=seed, n_restarts=0)
    loo.to_netcdf(out / "bayes_loo.nc")
    cal = calibrate(prob.gp, prob.observed, observation_sd=prob.photo_sd, n_observations=prob.n_photos,
                    seed=seed, n_ensembles=4, max_steps=8000)
    cmp_ = compare_with_optimum(cal, prob.optimum, prob.measured)
    cal.to_netcdf(out / "bayes_posterior_gp_flat.nc")
    cmp_.dataset.to_netcdf(out / "bayes_comparison_gp_flat.nc")
    figs = {
        "pair": plots.pair_plot(cal, out / "bayes_pair.png", prob.optimum, prob.measured,
                                solution_set=prob.solution.iso_points,
                                title="Posterior (GP surrogate, flat prior) with the RSM optimum"),
        "marginals": plots.marginals_plot(cal, out / "bayes_marginals.png", prob.optimum, prob.measured),
        "predictive": plots.predictive_plot(cal, out / "bayes_predictive.png", cmp_),
        "surface": plots.gp_surface_plot(cal.surrogate, out / "bayes_gp_surface.png", prob.optimum,
                                         prob.observed),
    }
    ds = cmp_.dataset
    obs_note = ("the paper reports no sd of its ten photos; ASSUMED photo sd "
                f"{prob.photo_sd:g} deg, so the observation's standard error is {np.sqrt(cal.observation_variance):.3f} deg"
                if not np.isfinite(float(prob.observations["repose_angle_sd"])) else
                f"photo sd {prob.photo_sd:g} deg from the observations")
    lines = [
        "## Bayesian calibration beside the RSM optimum",
        "",
        "One measured repose angle cannot fix three friction coefficients: the posterior shows which "
        "combinations are consistent with it, given the surrogate's own uncertainty.",
        "",
        "### Surrogates: leave-one-out error on Table 5",
        "",
        "| surrogate | LOO RMSE (deg) | predicted R^2 | GP 95% interval coverage |",
        "|---|---|---|---|",
    ]
    for s, r, p2, c in zip(loo.surrogate.values, loo.loo_rmse.values, loo.pred_r2.values, loo.loo_coverage95.values):
        lines.append(f"| {s} | {r:.3f} | {p2:.3f} | {'' if not np.isfinite(c) else f'{c:.2f}'} |")
    lines += [
        "",
        "GP LOO refits the hyper-parameters for every left-out run (honest; one optimisation from the default "
        "start per run here, `studies/bayes_vs_rsm.py` uses restarts and more kernels). On 17 BBD runs with 12 edge "
        "points, leaving out an edge point forces extrapolation, where the quadratic form wins.",
        "",
        "### Posterior (GP surrogate, uniform prior over the BBD box)",
        "",
        f"Likelihood: N(observed {prob.observed:g} deg | GP mean, variance = observation "
        f"{cal.observation_variance:.4f} + simulation scatter {cal.simulation_variance:.4f} "
        f"(GP white noise) + GP predictive variance); {obs_note}.",
        f"Sampler: emcee, {cal.run.settings['n_ensembles']} independent ensembles x {cal.run.settings['n_walkers']} walkers, "
        f"steps {list(map(int, cal.run.n_steps))}, max tau {cal.run.tau.max():.1f}, R-hat max {np.nanmax(cal.run.rhat):.3f}, "
        f"bulk ESS min {np.nanmin(cal.run.ess_bulk):.0f}, seed {seed}: "
        + ("**converged**." if cal.converged else "**NOT CONVERGED**: " + "; ".join(cal.messages) + "."),
        f"RSM optimum from the target optimiser (target {prob.observed:g}): "
        + ", ".join(f"{n} {v:.4f}" for n, v in prob.optimum.items()) + ".",
        "",
        cmp_.markdown(),
        "",
        f"The RSM optimum lies {'inside' if int(ds['optimum_in_hdr']) else 'OUTSIDE'} the joint 94% "
        "highest-posterior-density region. Quantile = posterior CDF at the optimum; contraction = "
        "1 - posterior variance / prior variance (0: the data taught nothing about that parameter).",
    ]
    if paper_optimum:
        lines.append("Paper's printed optimum (reference): "
                     + ", ".join(f"{n} {v:g}" for n, v in paper_optimum.items()) + ".")
    lines += ["", "Posterior correlations (the ridge of equally good parameter sets):", "",
              cmp_.correlation_markdown(), "", "Predictive repose angle (a new observed mean):", "",
              cmp_.predictive_markdown(), "",
              "Figures: " + ", ".join(f"`{Path(p).name}`" for p in figs.values())
              + "; data: `bayes_posterior_gp_flat.nc` (arviz InferenceData), `bayes_comparison_gp_flat.nc`, `bayes_loo.nc`.",
              f"({_fmt_versions(cal)}; {time.time() - t0:.1f} s.)", ""]
    return "\n".join(lines)
