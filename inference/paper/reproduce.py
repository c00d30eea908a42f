"""Reproduce the classical analysis of Tao et al. (2023) from its published input tables.

``reproduce(out_dir, seed=0)`` runs the whole pipeline on the bundled data
(:mod:`surrogate.paper_data`): Plackett-Burman screening (Table 3), the steepest-ascent
relative errors (Table 4), the Box-Behnken quadratic response surface (Table 6, Eq. 6, fit
statistics, canonical analysis) and the target optimisation at the measured repose angle
25.34 deg with its solution set.  It writes into ``out_dir``:

* ``report.md``: every reproduced number beside the paper's printed value and the difference,
  and a section naming each place where the paper is inconsistent;
* netCDF datasets (``pb_runs.nc``, ``pb_effects.nc``, ``ascent.nc``, ``bbd_runs.nc``,
  ``rsm_fit.nc``, ``solution_set.nc``);
* PNG plots (``pb_pareto.png``, ``response_surfaces.png`` as the paper's Fig. 8,
  ``predicted_vs_actual.png``, ``solution_set.png``);
* ``summary.json``: the headline numbers, machine-readable.

The paper's *published outputs* below (``PAPER``) are reference values for the comparison
only; every reproduced number is computed from the input tables.

Extension point: ``reproduce(..., bayesian_section=f)`` (or :func:`write_report`) appends a
section "Bayesian calibration" produced by ``f(result, out_dir) -> str`` (Markdown; put under
``## Bayesian calibration`` unless it starts with its own heading), e.g.
``lambda res, out: inference.paper.bayes.paper_comparison(out, seed=res.seed,
optimum=res.optimum.best, paper_optimum=...)``; without it the report carries a placeholder
line.  Further sections can be passed as ``extra_sections=[(title, f), ...]``.
"""
from __future__ import annotations

import json
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import pandas as pd
import xarray as xr

from surrogate import paper_data
from surrogate.ascent import ascent_table
from surrogate.designs import steepest_path_from_gradient
from surrogate.optimize import TargetSolution, optimize_target
from surrogate.rsm import QuadraticRSM, fit_quadratic_table
from surrogate.screening import ScreeningResult, analyze_pb_table

__all__ = ["PAPER", "MEASURED_REPOSE_ANGLE", "ReproductionResult", "run_pipeline", "write_report", "reproduce",
           "BAYESIAN_SECTION_TITLE"]

#: The measured (physical) repose angle of the paper, deg: the target of the calibration (an input).
MEASURED_REPOSE_ANGLE = 25.34
BAYESIAN_SECTION_TITLE = "Bayesian calibration"
BBD_NAMES = ["friction_pw", "friction_pp", "rolling_friction_pp"]
SYMBOL = {v: k for k, v in paper_data.PARAMETER_SYMBOLS.items()}

# Published outputs, as printed (strings keep the printed precision).  Reference values only.
PAPER = {
    "table3": {  # factor: (SS, F, p)
        "poisson_ratio": ("1.18", "0.73", "0.4564"), "density": ("0.55", "0.34", "0.6022"),
        "youngs_modulus": ("8.57", "5.29", "0.105"), "restitution_pp": ("1.69", "1.04", "0.3825"),
        "friction_pw": ("25.23", "15.58", "0.029"), "friction_pp": ("134.54", "83.06", "0.0028"),
        "rolling_friction_pp": ("69.70", "43.03", "0.0072"), "restitution_pw": ("1.54", "0.95", "0.4013"),
        "rolling_friction_pw": ("3.06", "1.89", "0.263"), "dummy_1": ("4.44", "2.74", "0.1963"),
        "dummy_2": ("2.54", "1.57", "0.2993"),
    },
    "table4_relative_error": ["13.97", "4.70", "1.30", "3.10", "24.60", "36.90"],
    "table6": {  # source (coded term, A=S5 B=S6 C=S7): (SS, df, MS, F, p)
        "Model": ("32.6", "9", "3.62", "27.81", "0.0001"),
        "A": ("8.72", "1", "8.72", "66.92", "<0.0001"), "B": ("5.92", "1", "5.92", "45.43", "0.0003"),
        "C": ("8.38", "1", "8.38", "64.38", "<0.0001"), "B:C": ("0.83", "1", "0.83", "6.36", "0.0397"),
        "A:B": ("0.15", "1", "0.15", "1.17", "0.3156"), "A:C": ("1.24", "1", "1.24", "9.55", "0.0176"),
        "A^2": ("3.04", "1", "3.04", "23.35", "0.0019"), "B^2": ("0.27", "1", "0.27", "2.07", "0.1938"),
        "C^2": ("3.84", "1", "3.84", "29.47", "0.0010"), "Residual": ("0.91", "7", "0.13", None, None),
        "Lack of Fit": ("0.85", "3", "0.28", "17.63", "0.009"), "Pure Error": ("0.064", "4", "0.016", None, None),
        "Cor Total": ("33.51", "16", None, None, None),
    },
    "fit": {"r2": "0.9728", "adj_r2": "0.9378", "cv_percent": "1.36"},
    "eq6": {"Intercept": "25.74", "A": "1.04", "B": "0.86", "C": "1.02", "A:B": "-0.20", "A:C": "0.56",
            "B:C": "0.45", "A^2": "0.85", "B^2": "-0.25", "C^2": "0.95"},
    "optimum": {"friction_pw": "0.310", "friction_pp": "0.424", "rolling_friction_pp": "0.085"},
    "verification": {"simulated_mean": "25.48", "relative_error_percent": "0.54"},
}


def _decimals(s: str) -> int:
    s = s.lstrip("<")
    return len(s.split(".")[1]) if "." in s else 0


def _matches(value: float, printed: str | None) -> bool | None:
    """Does ``value`` round to the printed number?  ``<x`` means value < x."""
    if printed is None:
        return None
    if printed.startswith("<"):
        return bool(value < float(printed[1:]))
    return bool(abs(value - float(printed)) <= 0.5 * 10 ** (-_decimals(printed)) + 1e-9)


@dataclass
class ReproductionResult:
    """Everything :func:`run_pipeline` computed (results objects and comparison tables)."""

    pb: ScreeningResult
    ascent: pd.DataFrame
    rsm: QuadraticRSM
    optimum: TargetSolution
    paper_point_predicted: float
    paper_point_se: float
    levels: xr.Dataset
    gradient_path: pd.DataFrame  # true steepest descent from the PB centre towards the target (not in the paper)
    comparisons: dict  # name -> DataFrame(quantity, reproduced, paper, difference, match)
    notes: list
    seed: int
    elapsed_s: float = 0.0
    files: list = field(default_factory=list)


def _row(quantity, value, printed, fmt="{:.4g}"):
    m = _matches(value, printed)
    if printed is None or printed.startswith("<"):
        diff = np.nan
    else:
        diff = value - float(printed)
    return {"quantity": quantity, "reproduced": value, "paper": printed if printed is not None else "",
            "difference": diff, "match": "" if m is None else ("yes" if m else "**NO**")}


def run_pipeline(seed: int = 0, n_starts: int = 50, n_iso: int = 2000) -> ReproductionResult:
    """Compute the paper's Tables 3, 4, 6, Eq. 6 and the optimum from the bundled input tables."""
    t0 = time.perf_counter()
    levels = paper_data.pb_levels_used()
    pb = analyze_pb_table(paper_data.load_table2_pb(), paper_data.factors_from_levels(levels), "repose_angle")
    asc = ascent_table(paper_data.load_table4_ascent(), BBD_NAMES, "repose_angle", MEASURED_REPOSE_ANGLE)
    # what the classical steepest-ascent recipe proposes: start at the PB centre, move along the first-order
    # gradient of the significant factors (coded units of the PB box) towards the target; others at centre
    pf = [f for f in pb.factors if f.name in BBD_NAMES]
    g = pb.params[BBD_NAMES].to_numpy()
    b0 = float(pb.params["Intercept"])
    gp = steepest_path_from_gradient(g, pf, step=0.25, n_steps=6, target=MEASURED_REPOSE_ANGLE,
                                     predicted_at_origin=b0)
    gpath = pd.DataFrame(gp.natural.values, columns=BBD_NAMES, index=pd.Index(gp.run.values, name="step"))
    for i, n in enumerate(BBD_NAMES):
        gpath[f"coded_{n}"] = gp.coded.values[:, i]
    gpath["first_order_prediction"] = b0 + gp.coded.values @ g
    bbd = paper_data.load_table5_bbd()
    rsm = fit_quadratic_table(bbd, paper_data.bbd_factors(bbd), "repose_angle")
    opt = optimize_target(rsm, MEASURED_REPOSE_ANGLE, n_starts=n_starts, n_iso=n_iso, seed=seed)
    ppoint = np.array([float(PAPER["optimum"][n]) for n in BBD_NAMES])
    pp, pse = rsm.predict(ppoint, return_se=True)

    comp = {}
    rows = []
    for name, (ss, F, p) in PAPER["table3"].items():
        e = pb.effects.loc[name]
        lab = f"{SYMBOL[name]} {name}"
        rows += [_row(f"{lab} SS", e["ss"], ss), _row(f"{lab} F", e["F"], F), _row(f"{lab} p", e["p"], p)]
    comp["table3"] = pd.DataFrame(rows)

    rows = []
    for (run, r), printed in zip(asc.iterrows(), PAPER["table4_relative_error"]):
        rows.append(_row(f"run {run} relative error (%)", r["relative_error_percent"], printed))
    comp["table4"] = pd.DataFrame(rows)

    rows = []
    lab = {"A": "S5", "B": "S6", "C": "S7", "A:B": "S5S6", "A:C": "S5S7", "B:C": "S6S7", "A^2": "S5^2",
           "B^2": "S6^2", "C^2": "S7^2"}
    for src, vals in PAPER["table6"].items():
        for col, printed in zip(["ss", "df", "ms", "F", "p"], vals):
            if printed is None:
                continue
            rows.append(_row(f"{lab.get(src, src)} {col}", float(rsm.anova.loc[src, col]), printed))
    comp["table6"] = pd.DataFrame(rows)

    rows = [_row("R^2", rsm.r2, PAPER["fit"]["r2"]), _row("adjusted R^2", rsm.adj_r2, PAPER["fit"]["adj_r2"]),
            _row("C.V. %", rsm.cv_percent, PAPER["fit"]["cv_percent"]),
            _row("predicted R^2 (not printed)", rsm.pred_r2, None),
            _row("adequate precision (not printed)", rsm.adeq_precision, None),
            _row("lack-of-fit p (printed in Table 6, not discussed)", rsm.lack_of_fit["p"], "0.009")]
    comp["fit"] = pd.DataFrame(rows)

    rows = [_row(f"{lab.get(t, t)} ({t})", float(rsm.params[t]), v) for t, v in PAPER["eq6"].items()]
    comp["eq6"] = pd.DataFrame(rows)

    rows = [_row("predicted repose angle at the paper's optimum (deg)", float(pp), None),
            _row("  difference from the 25.34 target (deg)", float(pp) - MEASURED_REPOSE_ANGLE, None)]
    for n in BBD_NAMES:
        lo, hi = opt.ranges.get(n, (np.nan, np.nan))
        inside = lo - 1e-9 <= float(PAPER["optimum"][n]) <= hi + 1e-9
        rows.append({"quantity": f"{SYMBOL[n]} {n}: paper optimum inside solution range [{lo:.4g}, {hi:.4g}]",
                     "reproduced": float(PAPER["optimum"][n]), "paper": PAPER["optimum"][n], "difference": 0.0,
                     "match": "yes" if inside else "**NO**"})
    v = PAPER["verification"]
    re = 100 * abs(float(v["simulated_mean"]) - MEASURED_REPOSE_ANGLE) / MEASURED_REPOSE_ANGLE
    rows.append(_row("verification relative error (%) from 25.48 vs 25.34", re, v["relative_error_percent"]))
    comp["optimum"] = pd.DataFrame(rows)

    notes = _inconsistency_notes(pb, asc, rsm, opt, levels, comp, float(pp))
    return ReproductionResult(pb=pb, ascent=asc, rsm=rsm, optimum=opt, paper_point_predicted=float(pp),
                              paper_point_se=float(pse), levels=levels, gradient_path=gpath, comparisons=comp, notes=notes, seed=seed,
                              elapsed_s=time.perf_counter() - t0)


def _inconsistency_notes(pb, asc, rsm, opt, levels, comp, pp) -> list[str]:
    notes = []
    d = levels.sel(factor=levels.factor.values[levels.differs.values])
    for n in d.factor.values:
        r = d.sel(factor=n)
        notes.append(f"Table 1 vs Table 2 levels: {str(r.symbol.values)} ({n}) is printed as "
                     f"{float(r.low_table1):g}-{float(r.high_table1):g} in Table 1 but Table 2 uses "
                     f"{float(r.low):g}/{float(r.high):g}; the analysis codes Table 2's levels (with Table 1's, the "
                     "PB runs are not two-level points).")
    t3 = comp["table3"]
    bad3 = t3[t3["match"] != "yes"]
    if len(bad3):
        notes.append("Table 3: recomputed values differ from the printed ones for: "
                     + "; ".join(f"{q} {v:.4g} vs {p}" for q, v, p in zip(bad3.quantity, bad3.reproduced, bad3.paper)))
    else:
        s3 = pb.effects.loc["youngs_modulus"]
        notes.append("Table 3: recomputing from Table 2 reproduces every printed SS, F and p, including S3 "
                     f"(Young's modulus: SS {s3['ss']:.2f}, F {s3['F']:.2f}, p {s3['p']:.3f}). The "
                     "residual (3 df, MS 1.62) pools the centre-point curvature with pure error, as the printed F "
                     "values require.")
    c = pb.curvature
    notes.append(f"Curvature (not reported by the paper): centre mean {c['mean_centre']:.2f} vs factorial mean "
                 f"{c['mean_factorial']:.2f}, F {c['F']:.3g}, p {c['p']:.2f}: no evidence of curvature over the PB box.")
    t4 = comp["table4"]
    bad4 = t4[t4["match"] != "yes"]
    if len(bad4):
        notes.append("Table 4 relative errors: printed " + ", ".join(f"{p}" for p in bad4.paper)
                     + " but |y - 25.34| / 25.34 gives " + ", ".join(f"{v:.2f}" for v in bad4.reproduced)
                     + " (runs " + ", ".join(q.split()[1] for q in bad4.quantity)
                     + "): these printed values are rounded to one decimal; run 3 remains the best run.")
    notes.append("Text vs Table 4: the text says the steepest ascent concerns S1, S2, S3, but Table 4 (and the "
                 "screening result) vary S5, S6, S7.")
    lof = rsm.lack_of_fit
    notes.append(f"Lack of fit is significant: F {lof['F']:.2f}, p {lof['p']:.3f} (Table 6 prints it, the text "
                 "does not discuss it): the quadratic model misses systematic variation relative to the very "
                 f"small pure error (MS {rsm.pure_error['ms']:.3f} from 5 centre replicates).")
    if rsm.adj_r2 - rsm.pred_r2 > 0.2:
        notes.append(f"Predicted R^2 = {rsm.pred_r2:.3f} (PRESS {rsm.press:.2f}) is more than 0.2 below the adjusted "
                     f"R^2 {rsm.adj_r2:.4f}; Design-Expert flags this gap (not reported in the paper).")
    cn = rsm.canonical
    outside = bool(np.any(np.abs(cn["stationary_coded"]) > 1))
    notes.append(f"Canonical analysis (not in the paper): the stationary point is a {cn['kind']} at coded "
                 + ", ".join(f"{x:.2f}" for x in cn["stationary_coded"])
                 + (" (outside the design box)" if outside else "") + "; eigenvalues "
                 + ", ".join(f"{x:.3f}" for x in cn["eigenvalues"]) + ".")
    notes.append(f"The optimum is not unique: every point of the iso-surface predicted = 25.34 inside the box is a "
                 f"solution ({len(opt.iso_points)} sampled); ranges on it: "
                 + "; ".join(f"{SYMBOL[n]} {a:.3f}-{b:.3f}" for n, (a, b) in opt.ranges.items())
                 + f". The paper's point predicts {pp:.2f} (its three printed decimals are rounded), i.e. it lies on "
                 "this surface to within rounding; it is one choice among many.")
    if "friction_pp" in opt.extreme_points:
        e = dict(zip(opt.factor_names, opt.extreme_points["friction_pp"]["max"]))
        notes.append("The paper's point sits near the end of the solution set with the largest S6 friction_pp: the "
                     "maximum S6 on the iso-surface is " + f"{e['friction_pp']:.4f} at S5 {e['friction_pw']:.4f}, "
                     f"S7 {e['rolling_friction_pp']:.4f} (paper: S6 0.424, S5 0.310, S7 0.085); the paper does not say "
                     "why this solution was chosen.")
    v = PAPER["verification"]
    re = 100 * abs(float(v["simulated_mean"]) - MEASURED_REPOSE_ANGLE) / MEASURED_REPOSE_ANGLE
    if not _matches(re, v["relative_error_percent"]):
        notes.append(f"Verification: (25.48 - 25.34) / 25.34 = {re:.2f} %, printed as {v['relative_error_percent']} %.")
    notes.append("Table 2's centre level of S3 is printed as 29.80 MPa, the midpoint of 9.88 and 49.80 is 29.84 "
                 "(coded -0.002); the analysis treats it as the centre.")
    return notes


# ----------------------------------------------------------------------------------- writing
def _md_table(df: pd.DataFrame) -> str:
    def fmt(v):
        if isinstance(v, (float, np.floating)):
            if not np.isfinite(v):
                return ""
            return f"{v:.4g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.3e}"
        return str(v)

    cols = list(df.columns)
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        out.append("| " + " | ".join(fmt(r[c]) for c in cols) + " |")
    return "\n".join(out)


def _provenance(seed) -> dict:
    import importlib.metadata as md

    vers = {}
    for pkg in ("numpy", "scipy", "statsmodels", "xarray", "pyDOE3", "jaxdem-calibration"):
        try:
            vers[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            vers[pkg] = "unknown"
    return {"source": paper_data.CITATION, "seed": int(seed), "python": platform.python_version(),
            "versions": "; ".join(f"{k} {v}" for k, v in vers.items()),
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "generator": "inference.paper.reproduce"}


def _write_netcdf(res: ReproductionResult, out: Path) -> list[Path]:
    prov = _provenance(res.seed)
    files = []

    def save(ds, name):
        ds.attrs.update({k: v for k, v in prov.items() if k not in ds.attrs or k != "source"})
        p = out / name
        ds.to_netcdf(p)
        files.append(p)

    save(paper_data.load_table2_pb(), "pb_runs.nc")
    ds = res.pb.to_dataset()
    ds = ds.assign_coords(symbol=("factor", [SYMBOL[n] for n in ds.factor.values]))
    save(ds, "pb_effects.nc")
    a = res.ascent
    ds = paper_data.load_table4_ascent()
    ds["relative_error_percent"] = ("run", a["relative_error_percent"].to_numpy())
    ds["relative_error_percent"].attrs.update(units="percent", target=MEASURED_REPOSE_ANGLE)
    save(ds, "ascent.nc")
    ds = paper_data.load_table5_bbd()
    ds["fitted"] = ("run", res.rsm.fitted)
    ds["residual"] = ("run", res.rsm.resid)
    ds["leverage"] = ("run", res.rsm.leverage)
    for v in ("fitted", "residual"):
        ds[v].attrs["units"] = "degree"
    save(ds, "bbd_runs.nc")
    ds = res.rsm.to_dataset()
    save(ds, "rsm_fit.nc")
    save(res.optimum.to_dataset(), "solution_set.nc")
    return files



def _save_figure(plt, fig, path: Path) -> Path:
    """Write ``fig`` as a PNG (110 dpi), close it, return the path."""
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

def _plots(res: ReproductionResult, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import stats

    files = []
    # Pareto chart of PB effects (|t| = sqrt(F), coloured by sign) with the t critical value
    e = res.pb.effects.sort_values("F", ascending=True)
    t = np.sqrt(e["F"].to_numpy())
    df = int(res.pb.anova.loc["Residual", "df"])
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    colors = ["tab:orange" if v > 0 else "tab:blue" for v in e["effect"]]
    ax.barh([f"{SYMBOL[n]} {n}" for n in e.index], t, color=colors)
    ax.axvline(stats.t.ppf(0.975, df), color="k", ls="--", lw=1, label=f"t(0.025, {df} df)")
    ax.set_xlabel("|t| of effect (orange: positive, blue: negative)")
    ax.set_title("Plackett-Burman effects on the repose angle (Table 2)")
    ax.legend(loc="lower right")
    fig.tight_layout()
    files.append(_save_figure(plt, fig, out / "pb_pareto.png"))

    # Response surfaces as Fig. 8: S5 x S7 and S6 x S7, third factor at its centre
    m = res.rsm
    g = np.linspace(-1, 1, 31)
    fig = plt.figure(figsize=(11, 4.6))
    for n, (i, j) in enumerate([(0, 2), (1, 2)]):
        ax = fig.add_subplot(1, 2, n + 1, projection="3d")
        A, B = np.meshgrid(g, g)
        x = np.zeros(A.shape + (3,))
        x[..., i], x[..., j] = A, B
        Z = m.predict_coded(x)
        fi, fj = m.factors[i], m.factors[j]
        ax.plot_surface(fi.to_natural(A), fj.to_natural(B), Z, cmap="viridis", alpha=0.9)
        ax.set_xlabel(f"{SYMBOL[fi.name]} {fi.name}")
        ax.set_ylabel(f"{SYMBOL[fj.name]} {fj.name}")
        ax.set_zlabel("repose angle (deg)")
        k = 3 - i - j
        ax.set_title(f"{SYMBOL[fi.name]} x {SYMBOL[fj.name]} ({SYMBOL[m.factors[k].name]} = {m.factors[k].centre:g})")
    fig.tight_layout()
    files.append(_save_figure(plt, fig, out / "response_surfaces.png"))

    fig, ax = plt.subplots(figsize=(4.8, 4.6))
    ax.scatter(m.y, m.fitted, color="tab:blue")
    lim = [min(m.y.min(), m.fitted.min()) - 0.3, max(m.y.max(), m.fitted.max()) + 0.3]
    ax.plot(lim, lim, "k--", lw=1)
    ax.set_xlim(lim)
    ax.set_ylim(lim)
    ax.set_xlabel("actual repose angle (deg, Table 5)")
    ax.set_ylabel("predicted (quadratic RSM, deg)")
    ax.set_title(f"Box-Behnken fit: R^2 {m.r2:.4f}")
    fig.tight_layout()
    files.append(_save_figure(plt, fig, out / "predicted_vs_actual.png"))

    iso = res.optimum.iso_points
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.9))
    pt = [float(PAPER["optimum"][n]) for n in BBD_NAMES]
    best = res.optimum.best_natural
    for ax, (i, j) in zip(axes, [(0, 1), (0, 2), (1, 2)]):
        ax.scatter(iso[BBD_NAMES[i]], iso[BBD_NAMES[j]], s=3, alpha=0.4, label="iso-surface sample")
        ax.scatter([pt[i]], [pt[j]], marker="*", s=150, color="tab:red", label="paper's optimum")
        ax.scatter([best[i]], [best[j]], marker="x", s=80, color="k", label="best (min SE)")
        ax.set_xlabel(f"{SYMBOL[BBD_NAMES[i]]} {BBD_NAMES[i]}")
        ax.set_ylabel(f"{SYMBOL[BBD_NAMES[j]]} {BBD_NAMES[j]}")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Solutions of predicted repose angle = {MEASURED_REPOSE_ANGLE} deg inside the design box")
    fig.tight_layout()
    files.append(_save_figure(plt, fig, out / "solution_set.png"))
    return files


def _report_markdown(res: ReproductionResult, out: Path, bayesian_section, extra_sections, started: float = 0.0) -> str:
    c = res.comparisons
    n_all = sum(len(d) for d in c.values())
    n_no = sum(int((d["match"] == "**NO**").sum()) for d in c.values())
    m, opt = res.rsm, res.optimum
    L = [
        "# Reproduction of Tao et al. (2023), green onion seed DEM calibration",
        "",
        f"Source: {paper_data.CITATION}. Computed from the paper's input tables (Tables 1, 2, 4, 5, bundled in "
        "`surrogate/data`); the paper's printed outputs are shown only for comparison. `match` = the reproduced "
        "value rounds to the printed one (`<x`: is below x); `difference` = reproduced - printed.",
        "",
        f"Seed {res.seed}; pipeline time {res.elapsed_s:.1f} s. {n_all - n_no} of {n_all} compared numbers match, "
        f"{n_no} do not (see 'Where the paper is inconsistent').",
        "",
        "## Plackett-Burman screening (Table 3)",
        "",
        f"Significant (p < 0.05): {', '.join(f'{SYMBOL[n]} {n}' for n in res.pb.significant)}. Residual: "
        f"{res.pb.anova.loc['Residual', 'ss']:.3f} on {int(res.pb.anova.loc['Residual', 'df'])} df "
        "(curvature pooled with pure error).",
        "",
        _md_table(c["table3"]),
        "",
        f"Curvature test (Design-Expert, vs pure error): SS {res.pb.curvature['ss']:.4f}, F {res.pb.curvature['F']:.4f}, "
        f"p {res.pb.curvature['p']:.3f}. Plot: `pb_pareto.png`.",
        "",
        "## Steepest ascent (Table 4)",
        "",
        _md_table(res.ascent.reset_index().rename(columns={"relative_error_signed_percent": "signed_%",
                                                             "relative_error_percent": "relative_error_%"})),
        "",
        _md_table(c["table4"]),
        "",
        "Not in the paper: the classical path of steepest *descent* towards 25.34 from the PB centre, along the "
        "first-order PB gradient of S5, S6, S7 (coded units of the PB box, 0.25 per step; other factors at their "
        "centre), with the first-order model's prediction. The paper instead moved in equal coded steps from the "
        "all-low to the all-high corner.",
        "",
        _md_table(res.gradient_path.reset_index()),
        "",
        "## Box-Behnken quadratic model (Table 6)",
        "",
        "Coding: " + "; ".join(f"{L_} = {SYMBOL[f.name]} {f.name} [{f.low:g}, {f.high:g}]"
                               for L_, f in zip("ABC", m.factors)) + ".",
        "",
        _md_table(c["table6"]),
        "",
        "### Fit statistics",
        "",
        _md_table(c["fit"]),
        "",
        "## Eq. 6 (coded coefficients)",
        "",
        _md_table(c["eq6"]),
        "",
        "Natural-unit coefficients (with standard errors; not printed in the paper):",
        "",
        _md_table(pd.DataFrame({"term": m.params_natural.index, "coef": m.params_natural.to_numpy(),
                                "se": m.bse_natural.to_numpy()})),
        "",
        "Canonical analysis: " + f"{m.canonical['kind']} at coded "
        + ", ".join(f"{x:.3f}" for x in m.canonical["stationary_coded"]) + " (natural "
        + ", ".join(f"{n} {x:.4g}" for n, x in zip(m.factor_names, m.canonical["stationary_natural"]))
        + f"), predicted {m.canonical['predicted']:.3f}; eigenvalues "
        + ", ".join(f"{x:.4f}" for x in m.canonical["eigenvalues"]) + ".",
        "",
        "Plots: `response_surfaces.png` (as Fig. 8), `predicted_vs_actual.png`.",
        "",
        f"## Optimum at the measured repose angle {MEASURED_REPOSE_ANGLE} deg",
        "",
        f"Design-Expert-style desirability (target {MEASURED_REPOSE_ANGLE}, limits {opt.limits[0]:g}-{opt.limits[1]:g}), "
        f"{opt.n_starts} seeded starts (seed {opt.seed}). Best (desirability {opt.best_desirability:.3f}, smallest "
        "standard error of the predicted mean among the desirability-1 solutions): "
        + ", ".join(f"{SYMBOL[n]} {n} {v:.4f}" for n, v in opt.best.items())
        + f", predicted {opt.best_predicted:.3f} (SE {opt.best_se:.3f}).",
        "",
        f"The paper's optimum ({', '.join(SYMBOL[n] + ' ' + PAPER['optimum'][n] for n in BBD_NAMES)}) predicts "
        f"{res.paper_point_predicted:.3f} deg (SE {res.paper_point_se:.3f}).",
        "",
        _md_table(c["optimum"]),
        "",
        f"Solution set: {len(opt.iso_points)} sampled points of the iso-surface (`solution_set.nc`, "
        "`solution_set.png`); each parameter's range on it:",
        "",
        _md_table(pd.DataFrame([{"parameter": f"{SYMBOL[n]} {n}", "min": a, "max": b}
                                for n, (a, b) in opt.ranges.items()])),
        "",
        "## Where the paper is inconsistent or silent",
        "",
    ]
    L += [f"- {n}" for n in res.notes]
    L += [""]
    if bayesian_section is None:
        L += [f"## {BAYESIAN_SECTION_TITLE}", "",
              "Not part of this run (no Bayesian section was supplied to `inference.paper.reproduce.write_report`).", ""]
    else:
        L += [_section(BAYESIAN_SECTION_TITLE, bayesian_section(res, out)), ""]
    for title, fn in extra_sections:
        L += [_section(title, fn(res, out)), ""]
    # every file of this run, also those the sections wrote (e.g. bayes_*)
    written = {Path(p).name for p in res.files} | {p.name for p in Path(out).iterdir()
                                                      if p.is_file() and p.stat().st_mtime >= started}
    L += ["## Files", ""] + [f"- `{n}`" for n in sorted(written)] + [""]
    return "\n".join(L)


def _section(title: str, text) -> str:
    """A report section: the callable's Markdown, under ``## title`` unless it starts with its own heading."""
    text = str(text).strip()
    return text if text.startswith("#") else f"## {title}\n\n{text}"


def _summary_json(res: ReproductionResult) -> dict:
    from surrogate.jsonable import jsonable

    return jsonable({
        "table3": {n: {"ss": r["ss"], "F": r["F"], "p": r["p"]} for n, r in res.pb.effects.iterrows()},
        "significant": res.pb.significant, "curvature": res.pb.curvature,
        "table4_relative_error_percent": list(res.ascent["relative_error_percent"]),
        "rsm": res.rsm.to_dict(), "optimum": res.optimum.to_dict(),
        "paper_point_predicted": res.paper_point_predicted,
        "n_compared": int(sum(len(d) for d in res.comparisons.values())),
        "n_mismatch": int(sum(int((d["match"] == "**NO**").sum()) for d in res.comparisons.values())),
        "seed": res.seed,
    })


def write_report(res: ReproductionResult, out_dir, *, plots: bool = True,
                 bayesian_section: Callable | None = None, extra_sections: Sequence = ()) -> Path:
    """Write netCDF datasets, plots, ``summary.json`` and ``report.md`` into ``out_dir``; return the report path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    started = time.time() - 1.0  # file system mtime resolution
    res.files = _write_netcdf(res, out)
    if plots:
        res.files += _plots(res, out)
    p = out / "summary.json"
    p.write_text(json.dumps(_summary_json(res), indent=1))
    res.files.append(p)
    report = out / "report.md"
    res.files.append(report)
    report.write_text(_report_markdown(res, out, bayesian_section, list(extra_sections), started))
    return report


def reproduce(out_dir="reproduce_out", *, seed: int = 0, plots: bool = True, bayesian_section: Callable | None = None,
              extra_sections: Sequence = (), n_starts: int = 50, n_iso: int = 2000) -> ReproductionResult:
    """Run :func:`run_pipeline` and :func:`write_report`; returns the result (``.files`` lists what was written)."""
    res = run_pipeline(seed=seed, n_starts=n_starts, n_iso=n_iso)
    write_report(res, out_dir, plots=plots, bayesian_section=bayesian_section, extra_sections=extra_sections)
    return res
