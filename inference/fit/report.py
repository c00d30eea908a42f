"""What ``demcal fit`` leaves in ``--out``: ``posterior.nc`` (arviz InferenceData), ``summary.json`` (the
contract below), ``report.md`` and its figures.

``summary.json``: ``{"engine", "preset", "config", "observables": [...], "piles", "cpu_hours", "converged",
"parameters": {NAME: {"median", "hdi_94": [lo, hi], "prior_range": [lo, hi]}}}`` plus what a reader needs to
trust it: ``fixed`` (every other parameter's value, SI),
``stopped_by`` (stable, budget, cpu_hours), ``sampler_converged``, ``map``, ``lab`` (its source,
piles, means, s.d.s and notes), ``discrepancy`` (per observable, 0: none), ``priors``, ``correlation`` (of the
observables of one pile), ``posterior_predictive`` (per observable: mean, s.d., and the lab's mean), ``seed``.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .likelihood import sd_widening
from .observables import OBSERVABLES

__all__ = ["summary", "write_outputs"]


def summary(result, lab, *, engine: str, preset: str, config: dict, fixed: dict | None = None) -> dict:
    """The ``summary.json`` object of a :class:`inference.fit.loop.FitResult`."""
    from inference.calibration.posterior import hdi

    cal, st = result.calibration, result.settings
    s = cal.samples
    params = {n: {"median": float(np.median(s[:, j])), "hdi_94": [float(v) for v in hdi(s[:, j])],
                  "prior_range": [float(st.lower[j]), float(st.upper[j])],
                  "prior": ("normal(%g, %g) truncated to the range" % tuple(st.priors[n])) if n in st.priors
                  else "uniform over the range"}
              for j, n in enumerate(st.names)}
    pp = cal.idata.posterior_predictive
    predictive = {q: {"mean": float(pp[q].mean()), "sd": float(pp[q].std()), "lab_mean": float(lab.mean[j]),
                      "lab_sd_one_pile": float(lab.sd[j]), "units": OBSERVABLES[q].units}
                  for j, q in enumerate(st.observables)}
    return {
        "engine": engine, "preset": preset, "config": config, "observables": list(st.observables),
        "piles": result.piles, "cpu_hours": result.cpu_hours, "converged": bool(result.converged),
        "parameters": params, "fixed": dict(fixed or {}),
        "stopped_by": result.stopped_by, "sampler_converged": bool(cal.converged),
        "map": {n: float(v) for n, v in zip(st.names, cal.map)},
        "lab": {"source": lab.source, "kind": lab.kind, "piles": lab.n_piles,
                "mean": dict(zip(lab.observables, map(float, lab.mean))),
                "sd_one_pile": dict(zip(lab.observables, map(float, lab.sd))), "notes": list(lab.notes),
                "sd_widening": sd_widening(lab)},
        "discrepancy": {q: float(st.discrepancy.get(q, 0.0)) for q in st.observables},
        "priors": {n: list(map(float, v)) for n, v in st.priors.items()},
        "correlation": np.round(np.asarray(result.correlation), 4).tolist(),
        "posterior_predictive": predictive, "iterations": int(result.history.sizes["iteration"]),
        "budget": int(st.budget), "seed": int(st.seed), "hdi_prob": 0.94,
    }


def write_outputs(result, lab, out, *, engine: str, preset: str, config: dict, references: dict | None = None,
                  fixed: dict | None = None) -> dict:
    """``posterior.nc``, ``history.nc``, ``summary.json``, the figures and ``report.md`` in ``out``; returns the
    summary.  ``references``: {label: {parameter: value}} drawn on the corner plot (e.g. a published optimum)."""
    from jaxdem.campaigns.store import write_atomic

    out = Path(out)
    s = summary(result, lab, engine=engine, preset=preset, config=config, fixed=fixed)
    from .simulator import FAILED_RUNS

    failed = out / FAILED_RUNS  # piles that failed (CampaignSimulator): counted in "piles", unmeasured
    s["failed_piles"] = json.loads(failed.read_text()) if failed.exists() else {}
    tmp = out / ".posterior.nc.tmp"
    result.calibration.to_netcdf(tmp)
    tmp.replace(out / "posterior.nc")
    write_atomic(result.history, out / "history.nc")
    figs = _figures(result, lab, out, references or {})
    (out / ".summary.json.tmp").write_text(json.dumps(s, indent=1))
    (out / ".summary.json.tmp").replace(out / "summary.json")
    (out / ".report.md.tmp").write_text(_report(s, figs))
    (out / ".report.md.tmp").replace(out / "report.md")
    return s


def _figures(result, lab, out: Path, references: dict) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    from .plots import corner, cost, history, predictive

    return {"corner": corner(result, out / "corner.png", references),
            "history": history(result, out / "hdi_history.png"),
            "predictive": predictive(result, lab, out / "predictive.png"),
            "cost": cost(result, out / "cost.png")}


def _report(s: dict, figs: dict) -> str:
    L = ["# demcal fit: calibration report", "",
         f"Engine **{s['engine']}**, preset **{s['preset']}**; {s['piles']} piles in {s['iterations']} iterations, "
         f"{s['cpu_hours']:.3g} CPU-hours; stopped by **{s['stopped_by']}**; "
         f"{'converged' if s['converged'] else 'NOT converged'} (sampler "
         f"{'converged' if s['sampler_converged'] else 'NOT converged'}).", "",
         f"Lab: `{s['lab']['source']}` ({s['lab']['kind']}, {s['lab']['piles']} piles). Observables calibrated "
         f"jointly: {', '.join(s['observables'])}.", ""]
    L += [f"- {n}" for n in s["lab"]["notes"]]
    wide = {q: f for q, f in s["lab"].get("sd_widening", {}).items() if f != 1.0}
    if wide:
        L.append("- the lab's s.d.s are estimated from its own piles, so the s.e. of each lab mean is widened to the "
                 "Student-t's 90 % interval (" + ", ".join(f"{q} x{f:.3g}" for q, f in wide.items()) + ")")
    if s.get("failed_piles"):
        L += ["", f"{len(s['failed_piles'])} pile(s) failed and were left out (counted in the piles, not measured; "
                  "`failed_runs.json`):"] + [f"- run {r}: {why}" for r, why in s["failed_piles"].items()]
    disc = {q: v for q, v in s["discrepancy"].items() if v > 0}
    L += ["", "Model discrepancy: " + (", ".join(f"{q} N(0, {v:g}^2)" for q, v in disc.items()) if disc
                                       else "none (the DEM is taken as the lab's model)"), "",
          "| parameter | median | 94 % HDI | prior range | prior | MAP |", "|---|---|---|---|---|---|"]
    for n, p in s["parameters"].items():
        L.append(f"| {n} | {p['median']:.4g} | [{p['hdi_94'][0]:.4g}, {p['hdi_94'][1]:.4g}] | "
                 f"[{p['prior_range'][0]:g}, {p['prior_range'][1]:g}] | {p['prior']} | {s['map'][n]:.4g} |")
    L += ["", "Posterior predictive against the lab (a new lab mean's predictive; lab s.d. of one pile):", "",
          "| observable | predictive mean | predictive s.d. | lab mean | lab s.d. | units |",
          "|---|---|---|---|---|---|"]
    for q, p in s["posterior_predictive"].items():
        L.append(f"| {q} | {p['mean']:.4g} | {p['sd']:.3g} | {p['lab_mean']:.4g} | {p['lab_sd_one_pile']:.3g} | "
                 f"{p['units']} |")
    L += ["", *[f"![{k}]({Path(v).name})" for k, v in figs.items()], ""]
    return "\n".join(L)
