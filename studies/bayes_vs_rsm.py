"""Bayesian calibration vs the response-surface optimum on the paper's Box-Behnken data.

    python studies/bayes_vs_rsm.py [--out studies/out] [--seed 0] [--quick]

On Tao et al. (2023) Table 5 (17 runs) and the measured repose angle 25.34 deg (mean of 10 photos):

1. leave-one-out RMSE of GP surrogates (several kernels, hyper-parameters refitted per fold) beside
   the quadratic RSM (PRESS);
2. the posterior with flat priors over the BBD box and with the measured-friction priors
   (seed-steel 0.326, seed-seed 0.493, sd ASSUMED_FRICTION_PRIOR_SD), for the GP and the RSM surrogate,
   each beside the RSM target optimum (computed by ``surrogate.optimize.optimize_target``);
3. the RSM solution set (the iso-surface predict == 25.34) drawn over the posterior, and the share of
   it inside the joint 94 % HPD region;
4. sensitivity to the ASSUMED photo sd (the paper gives none): 0.5, 1.0, 2.0 deg.

Writes ``bayes_vs_rsm.md``, netCDF files and PNG figures into ``--out``.
"""
from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import xarray as xr

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from inference.calibration import calibrate, compare_with_optimum, plots  # noqa: E402
from inference.paper.bayes import ASSUMED_FRICTION_PRIOR_SD, ASSUMED_PHOTO_SD_DEG, loo_table, paper_problem  # noqa: E402

PAPER_OPTIMUM = {"friction_pw": 0.310, "friction_pp": 0.424, "rolling_friction_pp": 0.085}  # reference only


def _hdr_share(cal, points) -> float:
    """Share of the RSM solution-set points inside the posterior's joint 94 % HPD region."""
    lp = cal.run.log_prob.reshape(-1)
    thr = np.quantile(lp, 0.06)
    x = np.column_stack([points[n].to_numpy() for n in cal.names])
    return float(np.mean(cal.log_posterior(x) >= thr))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "out"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="fewer kernels and no sensitivity runs")
    args = ap.parse_args(argv)
    warnings.filterwarnings("ignore", category=FutureWarning)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    prob = paper_problem(ASSUMED_PHOTO_SD_DEG, seed=args.seed)
    sol = prob.solution
    lines = ["# Bayesian calibration vs the RSM optimum (Tao et al. 2023, Table 5)", "",
             f"Observed repose angle {prob.observed:g} deg, mean of {prob.n_photos} photos. **ASSUMED** photo sd "
             f"{prob.photo_sd:g} deg (the paper reports none), so the observation's standard error is "
             f"{prob.photo_sd / np.sqrt(prob.n_photos):.3f} deg. Measured-friction priors: normal around the "
             f"inclined-plane values with **ASSUMED** sd {ASSUMED_FRICTION_PRIOR_SD:g}, truncated to the BBD box.",
             f"RSM target optimum (optimiser, seed {args.seed}): "
             + ", ".join(f"{n} {v:.4f}" for n, v in prob.optimum.items())
             + "; paper's printed optimum (reference): "
             + ", ".join(f"{n} {v:g}" for n, v in PAPER_OPTIMUM.items()) + ".", ""]

    # 1. surrogates
    kernels = ("quad+matern52", "matern52") if args.quick else ("quad+matern52", "matern52", "matern32", "rbf")
    loo = loo_table(kernels, seed=args.seed, n_restarts=0 if args.quick else 2)
    loo.to_netcdf(out / "loo.nc")
    lines += ["## 1. Leave-one-out error of the surrogates", "",
              "| surrogate | LOO RMSE (deg) | predicted R^2 | LOO 95% coverage |", "|---|---|---|---|"]
    for s, r, p2, c in zip(loo.surrogate.values, loo.loo_rmse.values, loo.pred_r2.values, loo.loo_coverage95.values):
        lines.append(f"| {s} | {r:.3f} | {p2:.3f} | {'' if not np.isfinite(c) else f'{c:.2f}'} |")
    lines += ["", prob.gp.summary().replace("\n", "  \n"), ""]

    # 2. posteriors
    runs = {}
    settings = [("gp", "flat", prob.gp, None), ("gp", "measured friction", prob.gp, prob.friction_priors()),
                ("rsm", "flat", prob.rsm, None), ("rsm", "measured friction", prob.rsm, prob.friction_priors())]
    summary_rows = []
    for sur_name, prior_name, sur, pri in settings:
        cal = calibrate(sur, prob.observed, observation_sd=prob.photo_sd, n_observations=prob.n_photos,
                        priors=pri, seed=args.seed)
        cmp_ = compare_with_optimum(cal, prob.optimum, prob.measured)
        key = f"{sur_name}_{prior_name.replace(' ', '_')}"
        runs[key] = (cal, cmp_)
        cal.to_netcdf(out / f"posterior_{key}.nc")
        cmp_.dataset.to_netcdf(out / f"comparison_{key}.nc")
        share = _hdr_share(cal, sol.iso_points)
        ds = cmp_.dataset
        lines += [f"## 2. Posterior: {sur_name.upper()} surrogate, {prior_name} prior", "",
                  f"{cal.likelihood.describe()['surrogate']}; likelihood variance = observation "
                  f"{cal.likelihood.observation_variance:.4f} + simulation {cal.likelihood.simulation_variance:.4f} "
                  "+ surrogate predictive variance. "
                  + ("converged" if cal.converged else "**NOT CONVERGED**: " + "; ".join(cal.messages))
                  + f" (R-hat max {np.nanmax(cal.run.rhat):.3f}, bulk ESS min {np.nanmin(cal.run.ess_bulk):.0f}, "
                  f"max tau {cal.run.tau.max():.1f} steps, acceptance {np.mean(cal.run.acceptance):.2f}).", "",
                  cmp_.markdown(), "",
                  f"RSM optimum in the joint 94% HPD region: {'yes' if int(ds['optimum_in_hdr']) else 'no'}; "
                  f"share of the RSM solution set ({len(sol.iso_points)} iso-surface points) inside it: {share:.2f}.",
                  "", "Correlations:", "", cmp_.correlation_markdown(), "", cmp_.predictive_markdown(), ""]
        summary_rows.append((sur_name, prior_name, cal, ds, share))
        tag = f"{sur_name.upper()}, {prior_name} prior"
        plots.pair_plot(cal, out / f"pair_{key}.png", prob.optimum, prob.measured, solution_set=sol.iso_points,
                        title=f"Posterior ({tag}), RSM optimum and solution set")
        plots.marginals_plot(cal, out / f"marginals_{key}.png", prob.optimum, prob.measured)
        plots.predictive_plot(cal, out / f"predictive_{key}.png", cmp_)
    plots.gp_surface_plot(runs["gp_flat"][0].likelihood.surrogate, out / "gp_surface.png", prob.optimum, prob.observed)

    names = list(prob.optimum)
    lines += ["## Summary: posterior median [94% HDI] per setting", "",
              "| surrogate | prior | " + " | ".join(names) + " | optimum in HPD | solution set in HPD |",
              "|---|---|" + "---|" * (len(names) + 2)]
    for sur_name, prior_name, cal, ds, share in summary_rows:
        cells = [f"{float(ds['posterior_median'][j]):.3f} "
                 f"[{float(ds['hdi_low'][j]):.3f}, {float(ds['hdi_high'][j]):.3f}]"
                 for j in range(len(names))]
        lines.append(f"| {sur_name} | {prior_name} | " + " | ".join(cells)
                     + f" | {'yes' if int(ds['optimum_in_hdr']) else 'no'} | {share:.2f} |")
    lines.append("")

    # 4. sensitivity to the assumed photo sd
    if not args.quick:
        lines += ["## 3. Sensitivity to the ASSUMED photo sd (GP surrogate, flat prior)", "",
                  "| photo sd (deg) | obs. s.e. (deg) | " + " | ".join(f"{n} 94% HDI width" for n in names)
                  + " | " + " | ".join(f"{n} contraction" for n in names) + " | optimum in HPD |",
                  "|---|---|" + "---|" * (2 * len(names) + 1)]
        sens = []
        for sd in (0.5, 1.0, 2.0):
            cal = calibrate(prob.gp, prob.observed, observation_sd=sd, n_observations=prob.n_photos, seed=args.seed)
            ds = compare_with_optimum(cal, prob.optimum).dataset
            w = ds["hdi_high"].values - ds["hdi_low"].values
            sens.append(np.concatenate([[sd], w, ds["contraction"].values]))
            lines.append(f"| {sd:g} | {sd / np.sqrt(prob.n_photos):.3f} | " + " | ".join(f"{v:.4f}" for v in w) + " | "
                         + " | ".join(f"{v:.2f}" for v in ds["contraction"].values)
                         + f" | {'yes' if int(ds['optimum_in_hdr']) else 'no'} |")
        xr.Dataset({"hdi_width": (("photo_sd", "parameter"), np.array(sens)[:, 1:1 + len(names)]),
                    "contraction": (("photo_sd", "parameter"), np.array(sens)[:, 1 + len(names):])},
                   coords={"photo_sd": [0.5, 1.0, 2.0], "parameter": names},
                   attrs={"seed": args.seed, "surrogate": "GP", "prior": "flat"}).to_netcdf(
                       out / "sensitivity_photo_sd.nc")
        lines.append("")
    lines.append(f"Run time {time.time() - t0:.0f} s; seed {args.seed}. Rerun: `python studies/bayes_vs_rsm.py`.")
    (out / "bayes_vs_rsm.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
