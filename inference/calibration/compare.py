"""The posterior beside the response-surface optimum: where the single RSM answer sits in the
distribution of parameter sets that are consistent with the observation.

Per parameter: posterior median, MAP, 94 % HDI, the optimum's quantile in the marginal and whether
it is inside the HDI, prior-to-posterior contraction ``1 - var_post / var_prior``; jointly: whether
the optimum lies in the 94 % highest-posterior-density region (its log density above the 6 %
quantile of the draws' log densities), posterior correlations (the ridge), and the posterior
predictive of a new observed value at the optimum and at the MAP.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import xarray as xr

from .posterior import HDI_PROB, Calibration, hdi

__all__ = ["Comparison", "compare_with_optimum"]


@dataclass
class Comparison:
    dataset: xr.Dataset

    def table(self) -> pd.DataFrame:
        ds = self.dataset
        pct = int(round(100 * ds.attrs["hdi_prob"]))
        df = pd.DataFrame({
            "RSM optimum": ds["rsm_optimum"].values,
            "posterior median": ds["posterior_median"].values,
            "MAP": ds["map"].values,
            f"{pct}% HDI low": ds["hdi_low"].values,
            f"{pct}% HDI high": ds["hdi_high"].values,
            "quantile of optimum": ds["optimum_quantile"].values,
            "optimum in HDI": ds["optimum_in_hdi"].values.astype(bool),
            "measured": ds["measured"].values,
            "contraction": ds["contraction"].values,
        }, index=pd.Index(ds.parameter.values, name="parameter"))
        return df

    def markdown(self) -> str:
        ds = self.dataset
        df = self.table()
        pct = int(round(100 * ds.attrs["hdi_prob"]))
        head = ["parameter", "RSM optimum", "posterior median", "MAP", f"{pct}% HDI", "quantile of optimum",
                "in HDI", "measured", "contraction"]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for n, r in df.iterrows():
            meas = "" if not np.isfinite(r["measured"]) else f"{r['measured']:.3f}"
            lines.append(f"| {n} | {r['RSM optimum']:.4f} | {r['posterior median']:.4f} | {r['MAP']:.4f} | "
                         f"[{r[f'{pct}% HDI low']:.4f}, {r[f'{pct}% HDI high']:.4f}] | "
                         f"{r['quantile of optimum']:.2f} | "
                         f"{'yes' if r['optimum in HDI'] else 'no'} | {meas} | {r['contraction']:.2f} |")
        return "\n".join(lines)

    def correlation_markdown(self) -> str:
        c = self.dataset["correlation"]
        names = list(c.parameter.values)
        lines = ["| | " + " | ".join(names) + " |", "|" + "---|" * (len(names) + 1)]
        for i, n in enumerate(names):
            lines.append(f"| {n} | " + " | ".join(f"{v:+.2f}" for v in c.values[i]) + " |")
        return "\n".join(lines)

    def predictive_markdown(self) -> str:
        ds = self.dataset
        u = ds.attrs.get("units", "")
        rows = [("observed", ds.attrs["observed"], np.sqrt(ds.attrs["observation_variance"]))]
        for where in ("optimum", "map"):
            rows.append((f"predictive at {'RSM optimum' if where == 'optimum' else 'MAP'}",
                         float(ds[f"predictive_mean_{where}"]), float(ds[f"predictive_sd_{where}"])))
        rows.append(("posterior predictive (all draws)", float(ds["predictive_mean_posterior"]),
                     float(ds["predictive_sd_posterior"])))
        lines = [f"| | mean ({u}) | sd ({u}) |", "|---|---|---|"]
        lines += [f"| {a} | {m:.3f} | {s:.3f} |" for a, m, s in rows]
        return "\n".join(lines)

    def to_json(self) -> dict:
        ds = self.dataset
        names = list(ds.parameter.values)
        return {
            "posterior": {n: {"median": float(ds["posterior_median"].sel(parameter=n)),
                              "hdi94": [float(ds["hdi_low"].sel(parameter=n)), float(ds["hdi_high"].sel(parameter=n))],
                              "map": float(ds["map"].sel(parameter=n))} for n in names},
            "rsm_optimum": {n: float(ds["rsm_optimum"].sel(parameter=n)) for n in names},
            "optimum_in_hdi": {n: bool(ds["optimum_in_hdi"].sel(parameter=n)) for n in names},
        }


def compare_with_optimum(cal: Calibration, optimum: dict, measured: dict | None = None,
                         hdi_prob: float = HDI_PROB) -> Comparison:
    """Compare a :class:`Calibration` with an optimum ``{name: value}`` (natural units; names of fixed
    parameters are ignored).  ``measured``: optional directly measured values to show beside them."""
    names = list(cal.names)
    missing = [n for n in names if n not in optimum]
    if missing:
        raise ValueError(f"optimum lacks value(s) for {missing}")
    measured = dict(measured or {})
    s = cal.samples
    opt = np.array([float(optimum[n]) for n in names])
    lohi = np.array([hdi(s[:, j], hdi_prob) for j in range(len(names))])
    quant = np.mean(s < opt, axis=0)
    prior_mean, prior_var = cal.prior.mean_var()
    post_var = s.var(axis=0, ddof=1)
    lp = cal.log_prob_samples
    thr = float(np.quantile(lp, 1.0 - hdi_prob))
    lp_opt = float(cal.log_posterior(opt)[0])
    mu_o, sd_o = cal.predictive(opt)
    mu_m, sd_m = cal.predictive(cal.map)
    pp = cal.predictive_samples
    corr = np.corrcoef(s.T) if len(names) > 1 else np.ones((1, 1))
    ds = xr.Dataset(
        {
            "rsm_optimum": ("parameter", opt),
            "posterior_median": ("parameter", np.median(s, axis=0)),
            "posterior_mean": ("parameter", s.mean(axis=0)),
            "posterior_sd": ("parameter", np.sqrt(post_var)),
            "map": ("parameter", cal.map),
            "hdi_low": ("parameter", lohi[:, 0]),
            "hdi_high": ("parameter", lohi[:, 1]),
            "optimum_quantile": ("parameter", quant, {"long_name": "posterior CDF at the RSM optimum"}),
            "optimum_in_hdi": ("parameter", ((opt >= lohi[:, 0]) & (opt <= lohi[:, 1])).astype(int)),
            "measured": ("parameter", np.array([float(measured.get(n, np.nan)) for n in names])),
            "prior_mean": ("parameter", prior_mean),
            "prior_sd": ("parameter", np.sqrt(prior_var)),
            "contraction": ("parameter", 1.0 - post_var / prior_var,
                            {"long_name": "1 - posterior variance / prior variance"}),
            "correlation": (("parameter", "parameter_2"), corr),
            "optimum_in_hdr": ((), int(lp_opt >= thr),
                               {"long_name": f"optimum inside the joint {hdi_prob:.0%} HPD region"}),
            "optimum_log_posterior": ((), lp_opt),
            "hdr_log_posterior_threshold": ((), thr),
            "predictive_mean_optimum": ((), float(mu_o[0]), {"units": cal.units}),
            "predictive_sd_optimum": ((), float(sd_o[0]), {"units": cal.units}),
            "predictive_mean_map": ((), float(mu_m[0]), {"units": cal.units}),
            "predictive_sd_map": ((), float(sd_m[0]), {"units": cal.units}),
            "predictive_mean_posterior": ((), float(pp.mean()), {"units": cal.units}),
            "predictive_sd_posterior": ((), float(pp.std(ddof=1)), {"units": cal.units}),
            "observed_quantile_in_predictive": ((), float(np.mean(pp < cal.observed))),
        },
        coords={"parameter": names, "parameter_2": names},
        attrs={"hdi_prob": hdi_prob, "observed": cal.observed, "observation_variance": cal.observation_variance,
               "simulation_variance": cal.simulation_variance, "units": cal.units, "response": cal.response,
               "surrogate": getattr(cal.surrogate, "label", "?"), "seed": cal.seed,
               "converged": int(cal.converged), "convergence_messages": "; ".join(cal.messages) or "none",
               "rhat_max": float(np.nanmax(cal.rhat)), "ess_bulk_min": float(np.nanmin(cal.ess_bulk)),
               "prior": "; ".join(f"{n}: {d}" for n, d in cal.prior.describe().items())},
    )
    return Comparison(ds)
