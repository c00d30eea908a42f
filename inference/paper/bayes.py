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
        rows.append(float(l["rmse"]))
        labels.append(f"GP {k}")
        cover.append(float(l["coverage95"]))
    q = quadratic_press(np.column_stack([f.to_coded(bbd[f.name].values) for f in factors]), y)
    rows.append(float(q["rmse"]))
    labels.append("quadratic RSM (PRESS)")
    cover.append(np.nan)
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

    Steps: fit and sample (:func:`_sample_paper_posterior`), the figures (:func:`_paper_figures`), the
    Markdown (:func:`_loo_markdown`, :func:`_posterior_markdown`, :func:`_closing_markdown`).

    Parameters
    ----------
    out_dir : str or Path
        Folder for ``bayes_*.nc`` and ``bayes_*.png`` (created).
    seed : int
        Seed of the GP restarts, the optimiser and the sampler.
    photo_sd : float
        sd of one photo, used where the observations have none (the paper's have none).
    optimum : dict, optional
        The RSM optimum ``{name: value}`` to compare with (e.g. the reproduction's own ``res.optimum.best``);
        default: recomputed with :func:`surrogate.optimize.optimize_target` (same seed).
    paper_optimum : dict, optional
        The paper's printed optimum, shown as a reference line only.

    Returns
    -------
    str
        The Markdown section.
    """
    t0 = time.time()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    prob, loo, cal, cmp_ = _sample_paper_posterior(out, seed, photo_sd, optimum)
    figs = _paper_figures(out, prob, cal, cmp_)
    lines = (_loo_markdown(loo) + _posterior_markdown(prob, cal, cmp_, seed, paper_optimum)
             + _closing_markdown(cal, cmp_, figs, t0))
    return "\n".join(lines)


def _sample_paper_posterior(out: Path, seed: int, photo_sd: float, optimum: dict | None):
    """Fit the surrogates, compute the LOO table, sample the posterior and compare it with the optimum.

    Writes ``bayes_loo.nc``, ``bayes_posterior_gp_flat.nc`` and ``bayes_comparison_gp_flat.nc`` into ``out``.

    Parameters
    ----------
    out : Path
        The output folder.
    seed, photo_sd, optimum
        As :func:`paper_comparison`.

    Returns
    -------
    tuple
        ``(PaperProblem, LOO Dataset, Calibration, Comparison)``.
    """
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
    return prob, loo, cal, cmp_


def _paper_figures(out: Path, prob: PaperProblem, cal: Calibration, cmp_: Comparison) -> dict:
    """The pair, marginal, predictive and GP-surface plots.

    Parameters
    ----------
    out : Path
        The output folder.
    prob, cal, cmp_
        From :func:`_sample_paper_posterior`.

    Returns
    -------
    dict
        ``pair``, ``marginals``, ``predictive``, ``surface`` -> the PNG paths.
    """
    from inference.calibration import plots

    return {
        "pair": plots.pair_plot(cal, out / "bayes_pair.png", prob.optimum, prob.measured,
                                solution_set=prob.solution.iso_points,
                                title="Posterior (GP surrogate, flat prior) with the RSM optimum"),
        "marginals": plots.marginals_plot(cal, out / "bayes_marginals.png", prob.optimum, prob.measured),
        "predictive": plots.predictive_plot(cal, out / "bayes_predictive.png", cmp_),
        "surface": plots.gp_surface_plot(cal.surrogate, out / "bayes_gp_surface.png", prob.optimum,
                                         prob.observed),
    }


def _loo_markdown(loo: xr.Dataset) -> list[str]:
    """The section's heading and the leave-one-out table of the surrogates, as Markdown lines."""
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
    for s, r, p2, c in zip(loo.surrogate.values, loo.loo_rmse.values, loo.pred_r2.values,
                           loo.loo_coverage95.values):
        lines.append(f"| {s} | {r:.3f} | {p2:.3f} | {'' if not np.isfinite(c) else f'{c:.2f}'} |")
    lines += [
        "",
        "GP LOO refits the hyper-parameters for every left-out run (honest; one optimisation from the default "
        "start per run here, `studies/bayes_vs_rsm.py` uses restarts and more kernels). On 17 BBD runs with 12 "
        "edge points, leaving out an edge point forces extrapolation, where the quadratic form wins.",
        "",
    ]
    return lines


def _posterior_markdown(prob: PaperProblem, cal: Calibration, cmp_: Comparison, seed: int,
                        paper_optimum: dict | None) -> list[str]:
    """Likelihood, sampler, the comparison table and where the optimum lies, as Markdown lines.

    Parameters
    ----------
    prob, cal, cmp_
        From :func:`_sample_paper_posterior`.
    seed : int
        The sampler's seed (reported).
    paper_optimum : dict or None
        The paper's printed optimum (a reference line).

    Returns
    -------
    list of str
        The lines.
    """
    ds = cmp_.dataset
    obs_note = ("the paper reports no sd of its ten photos; ASSUMED photo sd "
                f"{prob.photo_sd:g} deg, so the observation's standard error is "
                f"{np.sqrt(cal.observation_variance):.3f} deg"
                if not np.isfinite(float(prob.observations["repose_angle_sd"])) else
                f"photo sd {prob.photo_sd:g} deg from the observations")
    run = cal.run
    lines = [
        "### Posterior (GP surrogate, uniform prior over the BBD box)",
        "",
        f"Likelihood: N(observed {prob.observed:g} deg | GP mean, variance = observation "
        f"{cal.observation_variance:.4f} + simulation scatter {cal.simulation_variance:.4f} "
        f"(GP white noise) + GP predictive variance); {obs_note}.",
        f"Sampler: emcee, {run.settings['n_ensembles']} independent ensembles x {run.settings['n_walkers']} "
        f"walkers, steps {list(map(int, run.n_steps))}, max tau {run.tau.max():.1f}, R-hat max "
        f"{np.nanmax(run.rhat):.3f}, bulk ESS min {np.nanmin(run.ess_bulk):.0f}, seed {seed}: "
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
    return lines


def _closing_markdown(cal: Calibration, cmp_: Comparison, figs: dict, t0: float) -> list[str]:
    """Correlations, the predictive table, the files written and the versions, as Markdown lines.

    Parameters
    ----------
    cal, cmp_
        From :func:`_sample_paper_posterior`.
    figs : dict
        The figures' paths (:func:`_paper_figures`).
    t0 : float
        ``time.time()`` at the start (the section reports its time).

    Returns
    -------
    list of str
        The lines.
    """
    return ["", "Posterior correlations (the ridge of equally good parameter sets):", "",
            cmp_.correlation_markdown(), "", "Predictive repose angle (a new observed mean):", "",
            cmp_.predictive_markdown(), "",
            "Figures: " + ", ".join(f"`{Path(p).name}`" for p in figs.values())
            + "; data: `bayes_posterior_gp_flat.nc` (arviz InferenceData), `bayes_comparison_gp_flat.nc`, "
            "`bayes_loo.nc`.",
            f"({_fmt_versions(cal)}; {time.time() - t0:.1f} s.)", ""]
