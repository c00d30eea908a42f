"""The report of ``studies/paper_scale.py``: the two fits, the classical procedure and the DEM at each estimate,
side by side with the paper's optimum (``studies/results/paper_scale/report.md``).  Simulates nothing."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from paper_scale import INCLINED, N_PHOTOS, OBSERVED, _factors, _lab


def _settings(a, name: str):
    """The settings fit ``name`` ran with (the inclined-plane priors for ``fit_prior``, flat for ``fit_flat``)."""
    from inference.fit import FitSettings

    priors = {n: (v, a.prior_sd) for n, v in INCLINED.items()} if name == "fit_prior" else {}
    return FitSettings(_factors(), ("repose_angle_silhouette",), a.budget, batch=a.batch, priors=priors, seed=a.seed)


def _piles(a, name: str, st):
    """The parameters and observables of fit ``name``'s simulated piles."""
    from inference.fit.loop import _load_plan, pile_values

    plan = _load_plan(a.out / name, st.names)
    with xr.open_dataset(a.out / name / "runs.nc") as runs:
        return pile_values(runs.load(), plan[plan["run"].isin(runs["run"].values)], st.names, st.observables)


def _refit(a, name: str, photo_sd: float):
    """The posterior of fit ``name``'s piles under another assumed photo s.d. (no DEM), and its settings."""
    from inference.fit.loop import LOOP_SAMPLER, posterior

    st = _settings(a, name)
    X, Y = _piles(a, name, st)
    cal, _, _ = posterior(X, Y, _lab(photo_sd), st, 9000, dict(LOOP_SAMPLER), seed=a.seed + 9000)
    return cal, st


def _paper_inside(cal, st) -> dict:
    """Is the paper's optimum inside the posterior: per parameter inside the 94 % HDI, and the share of the
    posterior's draws with a higher density than the optimum (its highest-posterior-density level)."""
    from inference.calibration.posterior import hdi
    from inference.paper.published import PAPER

    x = np.array([[float(PAPER["optimum"][n]) for n in st.names]])
    lp = cal.prior.logpdf(x) + cal.likelihood.loglike(x)
    inside = {n: bool(hdi(cal.samples[:, j])[0] <= x[0, j] <= hdi(cal.samples[:, j])[1])
              for j, n in enumerate(st.names)}
    return {"inside_hdi": inside, "hpd_level": float(np.mean(cal.log_prob_samples > lp[0]))}


def _paper_optimum() -> dict:
    from inference.paper.published import PAPER

    return {n: float(v) for n, v in PAPER["optimum"].items()}


def _fit_rows(a) -> list:
    rows = []
    for name in ("fit_prior", "fit_flat"):
        p = a.out / name / "summary.json"
        if not p.exists():
            continue
        s = json.loads(p.read_text())
        cal, st = _refit(a, name, a.photo_sd)
        rows.append({"method": f"demcal fit ({'inclined-plane priors' if name == 'fit_prior' else 'flat priors'})",
                     "summary": s, "paper": _paper_inside(cal, st)})
    return rows


def _optimum_table(a) -> pd.DataFrame | None:
    p = a.out / "optimum" / "optimum.nc"
    if not p.exists():
        return None
    runs = json.loads((a.out / "optimum" / "labels.json").read_text())
    labels = list(runs)
    with xr.open_dataset(p) as ds:
        ds = ds.sel(run=[runs[k] for k in labels])
        v = ds["repose_angle_silhouette"].values.astype(float)
        g = ds["repose_angle"].values.astype(float)
        cpu = ds["cpu_seconds"].values if "cpu_seconds" in ds else np.full(len(labels), np.nan)
    return pd.DataFrame({"point": labels, "silhouette mean (deg)": np.nanmean(v, 1),
                         "s.e.": np.nanstd(v, 1, ddof=1) / np.sqrt(np.isfinite(v).sum(1)),
                         "geometric mean (deg)": np.nanmean(g, 1), "piles": np.isfinite(v).sum(1),
                         "cpu_hours": cpu / 3600.0})


def _floor_rows(a) -> list:
    """Where the DEM can reach the target: per fit, the surrogate's lowest and highest mean angle over the PB box
    (an 11^3 grid), where the lowest is, its s.d., the mean at the paper's optimum, and the lowest pile."""
    from inference.fit.loop import fit_surrogates

    rows = []
    for name in ("fit_prior", "fit_flat"):
        if not (a.out / name / "summary.json").exists():
            continue
        st = _settings(a, name)
        X, Y = _piles(a, name, st)
        gp = fit_surrogates(X, Y, st, 9000)[0]
        axes = [np.linspace(lo, hi, 11) for lo, hi in zip(st.lower, st.upper)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(axes))
        mean, sd = (np.asarray(v) for v in gp.predict(grid))
        x_opt = np.array([[_paper_optimum()[n] for n in st.names]])
        m_opt, s_opt = (float(np.asarray(v)[0]) for v in gp.predict(x_opt))
        i = int(np.argmin(mean))
        rows.append({"fit": name, "low": float(mean[i]), "low_sd": float(sd[i]),
                     "at": dict(zip(st.names, grid[i].round(3).tolist())), "high": float(mean.max()),
                     "paper": (m_opt, s_opt), "lowest_pile": float(np.nanmin(Y[:, 0])), "piles": len(Y),
                     "noise_sd": float(np.sqrt(gp.noise_variance))})
    return rows


def _sd_rows(a) -> list:
    from inference.calibration.posterior import hdi

    if not (a.out / "fit_prior" / "runs.nc").exists():
        return []
    rows = []
    for sd in (0.5, 1.0, 2.0):
        cal, st = _refit(a, "fit_prior", sd)
        rows.append((sd, {n: hdi(cal.samples[:, j]).tolist() for j, n in enumerate(st.names)}, bool(cal.converged)))
    return rows


PILE_SCALE = Path(__file__).resolve().parent / "results" / "pile_scale"


def _replicates_note(a, factorial_runs: int = 12) -> list:
    """Why ``a.replicates`` piles per design point: the pile-scale study's per-pile s.d. of the silhouette angle
    (2000 seeds, ``edem``, pooled over its settings) and its three effects (PB high - low), as the expected
    |effect| / s.e. of a ``factorial_runs``-run PB screening with 1, 2, 3 piles per point."""
    import pandas as pd

    if not (PILE_SCALE / "stats.csv").exists() or not (PILE_SCALE / "effects.csv").exists():
        return []
    st, ef = pd.read_csv(PILE_SCALE / "stats.csv"), pd.read_csv(PILE_SCALE / "effects.csv")
    q = "repose_angle_silhouette"
    sd = st[(st.n_seeds == 2000) & (st.model == "edem") & (st.observable == q)]
    sigma = float(np.sqrt(np.average(sd["sd"] ** 2, weights=sd["n"] - 1)))
    eff = ef[(ef.n_seeds == 2000) & (ef.model == "edem") & (ef.observable == q)].set_index("factor")["effect"]
    small = float(eff.abs().min())
    fewest = next(r for r in range(1, 100) if small / (2 * sigma / np.sqrt(factorial_runs * r)) >= 4.0)
    rows = ["| factor | effect (deg) | " + " | ".join(f"{r} pile(s): effect / s.e." for r in (1, 2, 3)) + " |",
            "|---|---|---|---|---|"]
    for f, e in eff.items():
        rows.append(f"| {f} | {e:+.2f} | " + " | ".join(
            f"{abs(e) / (2 * sigma / np.sqrt(factorial_runs * r)):.1f}" for r in (1, 2, 3)) + " |")
    return [f"Piles per design point ({a.replicates}): from the pile-scale study (`studies/results/pile_scale/`), "
            f"one 2000-seed pile's silhouette angle scatters by {sigma:.2f} deg (s.d., pooled over its settings); "
            f"a PB effect (high - low) over {factorial_runs} runs with r piles each has s.e. "
            f"2 sd / sqrt({factorial_runs} r). The study's effects (the other two frictions at the optimum) "
            "against that s.e.:", "", *rows, "",
            f"With {a.replicates} pile(s) per point the smallest of them stands at "
            f"{small / (2 * sigma / np.sqrt(factorial_runs * a.replicates)):.1f} s.e. (one pile: "
            f"{small / (2 * sigma / np.sqrt(factorial_runs)):.1f}); the fewest piles per point that put every "
            f"effect beyond 4 s.e. of the pile noise alone: {fewest}.", "",
            *_screening_note(a, sigma, factorial_runs)]


def _screening_note(a, sigma: float, factorial_runs: int) -> list:
    """The classical stage's PB screening recomputed from its store, with the centre points' curvature pooled
    into the residual (as Tao et al.'s Table 3 and the procedure) and as its own term."""
    import xarray as xr

    from inference.virtual.classical import _response
    from inference.virtual.lab import pb_factors
    from surrogate.coding import Factor
    from surrogate.designs import plackett_burman
    from surrogate.screening import analyze_pb

    path = a.out / "classical" / "pb.nc"
    if not path.exists():
        return []
    factors = pb_factors()
    pb = plackett_burman(factors, n_center=3, n_dummy=2, seed=a.seed)
    nat, names = pb["natural"].values, [str(f) for f in pb.factor.values]
    with xr.open_dataset(path) as ds:
        if not all(np.allclose(ds[f.name].values, nat[:, names.index(f.name)]) for f in factors):
            return ["(the PB store's design is not the seeded design of this `--seed`: screening not recomputed)", ""]
        y, _ = _response(ds.load())
    allf = factors + [Factor(n, -1.0, 1.0, "-") for n in names if n not in {f.name for f in factors}]
    res = {c: analyze_pb(nat, y, allf, response="repose_angle", curvature=c) for c in ("pooled", "separate")}
    fr = ["friction_pw", "friction_pp", "rolling_friction_pp"]
    pooled, sep = res["pooled"].effects.loc[fr], res["separate"].effects.loc[fr]
    cv = res["separate"].curvature
    single = 2 * sigma / np.sqrt(factorial_runs * a.replicates)
    rows = ["| factor | effect in the PB run (deg) | p, curvature pooled (the paper's) | p, curvature its own term |",
            "|---|---|---|---|"]
    rows += [f"| {f} | {2 * pooled.loc[f, 'coef']:+.2f} | {pooled.loc[f, 'p']:.3g} | {sep.loc[f, 'p']:.3g} |"
             for f in fr]
    hidden = bool((sep["p"] < 0.05).all() and not (pooled["p"] < 0.05).all())
    lead = "What limited the screening in the run was not the piles per point. " if hidden else ""
    return [lead + "The PB run's centre points stood "
            f"{cv['coef']:.2f} deg above the factorial mean (curvature p {cv['p']:.3g}); pooled into the residual, as "
            f"the paper's Table 3 does, that curvature set each effect's s.e. to {2 * pooled['coef_se'].iloc[0]:.2f} "
            f"deg, where the piles' own scatter gives {single:.2f}; with the curvature as its own term the same runs "
            "give:", "", *rows, ""]


def write_report(a) -> Path:
    from inference.paper.published import PAPER

    a.report_dir.mkdir(parents=True, exist_ok=True)
    L = ["# The paper's case at the paper's scale (issue #37, item 2)", "",
         f"Observed: {OBSERVED} deg, the mean of {N_PHOTOS} photos (Tao et al. 2023); photo s.d. assumed "
         f"{a.photo_sd:g} deg; compared with the simulated whole-pile silhouette angle. DEM: jaxdem `medium` (2000 "
         "seeds), rolling model `edem`; calibrated friction_pw, friction_pp, rolling_friction_pp in the PB ranges, "
         "the others at the measured values (demcal fit) or the PB centre (the classical procedure, as the paper).",
         "", f"Paper optimum: {json.dumps({k: float(v) for k, v in PAPER['optimum'].items()})}.", ""]
    for r in _fit_rows(a):
        s = r["summary"]
        PAPER_OPTIMUM = _paper_optimum()  # noqa: N806
        L += [f"## {r['method']}", "", f"{s['piles']} piles, {s['cpu_hours']:.3g} CPU-hours, stopped by "
              f"{s['stopped_by']}, {'converged' if s['converged'] else 'NOT converged'}.", "",
              "| parameter | median | 94 % HDI | paper optimum inside the HDI |", "|---|---|---|---|"]
        for n, p in s["parameters"].items():  # inside the HDI printed (the fit's own, final sampler)
            inside = p["hdi_94"][0] <= float(PAPER_OPTIMUM[n]) <= p["hdi_94"][1]
            L.append(f"| {n} | {p['median']:.4g} | [{p['hdi_94'][0]:.4g}, {p['hdi_94'][1]:.4g}] | {inside} |")
        L += ["", f"The paper's optimum lies at the {100 * r['paper']['hpd_level']:.0f} % highest-posterior-density "
              "level (0 %: the mode; near 100 %: outside the posterior's mass), on the posterior recomputed from the "
              "same piles with the loop's sampler (the table's HDIs are the fit's own, final sampler).", ""]
    cl = a.out / "classical" / "summary.json"
    if cl.exists():
        c = json.loads(cl.read_text())
        v = c["verification"]
        dem_h = sum(x for x in c["dem_seconds"].values() if np.isfinite(x)) / 3600.0
        L += ["## Classical procedure at 2000 seeds", "", f"{c['total_piles']} piles ({a.replicates} per design "
              f"point; piles per stage {json.dumps(c['runs'])}), {dem_h:.3g} h of DEM wall time (both workers); "
              f"significant in the PB screening: {', '.join(c['significant'])}; estimate " + ", ".join(
                  f"{n}={c['estimate'][n]:.4g}" for n in ("friction_pw", "friction_pp", "rolling_friction_pp")),
              f"; the RSM predicts {v['rsm_predicted']:.2f} deg there and {v['angle_n']} new piles gave "
              f"{v['angle_mean']:.2f} +- {v['angle_sd']:.2f} deg (s.d.), {v['relative_error_percent']:.1f} % from "
              f"the observed {OBSERVED}.", "",
              f"Solution set (RSM within the target's tolerance; reachable: {c['reachable']}):", "",
              "| parameter | solution range | paper optimum inside |", "|---|---|---|"]
        for n, (lo, hi) in c["solution_ranges"].items():
            po = _paper_optimum().get(n)
            L.append(f"| {n} | [{lo:.4g}, {hi:.4g}] | {'' if po is None else lo <= po <= hi} |")
        L += [""] + [f"- {x}" for x in c.get("notes", [])] + [""] + _replicates_note(a)
    t = _optimum_table(a)
    if t is not None:
        L += ["## The DEM at each estimate", "", "| " + " | ".join(t.columns) + " |", "|---" * len(t.columns) + "|"]
        L += ["| " + " | ".join(v if isinstance(v, str) else f"{v:.3g}" for v in row) + " |"
              for row in t.itertuples(index=False)]
        L.append("")
    fl = _floor_rows(a)
    if fl:
        L += ["## Can this DEM reach 25.34 deg in the paper's box?", "",
              "Each fit's surrogate (the GP of its piles) over an 11^3 grid of the PB box: its lowest and highest mean "
              "silhouette angle, where the lowest lies, and its mean at the paper's optimum; beside it the lowest "
              "single pile and the surrogate's pile-noise s.d.", "",
              "| fit | piles | lowest mean (deg) | at | highest mean (deg) | at the paper optimum (deg) "
              "| lowest pile (deg) | pile noise s.d. (deg) |", "|---|---|---|---|---|---|---|---|"]
        L += [f"| {r['fit']} | {r['piles']} | {r['low']:.2f} +- {r['low_sd']:.2f} | "
              + ", ".join(f"{k}={v:g}" for k, v in r["at"].items())
              + f" | {r['high']:.2f} | {r['paper'][0]:.2f} +- {r['paper'][1]:.2f} | {r['lowest_pile']:.2f} | "
              f"{r['noise_sd']:.2f} |" for r in fl]
        L += [""] + [f"- {r['fit']}: the target is {abs(OBSERVED - r['low']):.2f} deg "
                     f"{'above' if OBSERVED > r['low'] else 'below'} the box's lowest mean, "
                     f"{(OBSERVED - r['low']) / (r['high'] - r['low']):.0%} of the way from it to the highest."
                     for r in fl]
        L += ["", "Near or below the floor, the posterior is pressed into the corner where the angle is lowest, and "
              "its HDIs there say where the box ends rather than where the seed's parameters are; the surrogate "
              "whose piles reach the corner is the one to trust for the floor.", ""]
    sd = _sd_rows(a)
    if sd:
        L += ["## The assumed photo s.d., varied (the prior fit's piles, posterior recomputed)", "",
              "The loop's sampler (short chains, checked): where its verdict is 'no', the chains did not agree and a "
              "wide HDI may be a second mode they visited rather than the posterior's width; the fit's own final "
              "posterior at 1 deg is the table above.", "",
              "| photo s.d. (deg) | " + " | ".join(f"{n} 94 % HDI" for n in sd[0][1]) + " | sampler converged |",
              "|---|" + "---|" * (len(sd[0][1]) + 1)]
        L += [f"| {v:g} | " + " | ".join(f"[{h[0]:.3g}, {h[1]:.3g}]" for h in d.values())
              + f" | {'yes' if ok else 'no'} |" for v, d, ok in sd]
    path = a.report_dir / "report.md"
    path.write_text("\n".join(L) + "\n")
    return path
