"""The classical pipeline of Tao et al. (2023) on its published input tables, and the comparison of every
reproduced number with the printed one (:func:`run_pipeline`).

Steps: Plackett-Burman screening of Table 2 (Table 3), the steepest-ascent relative errors of Table 4, the
classical path of steepest descent from the PB centre (not in the paper, :func:`gradient_path`), the
Box-Behnken quadratic response surface of Table 5 (Table 6, Eq. 6), the target optimisation at the measured
repose angle with its solution set, then the comparison tables (:func:`compare_with_paper`) and the notes on
where the paper is inconsistent or silent (:func:`inconsistency_notes`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import xarray as xr

from surrogate import paper_data
from surrogate.ascent import ascent_table
from surrogate.designs import steepest_path_from_gradient
from surrogate.optimize import TargetSolution, optimize_target
from surrogate.rsm import QuadraticRSM, fit_quadratic_table
from surrogate.screening import ScreeningResult, analyze_pb_table

from .published import BBD_NAMES, MEASURED_REPOSE_ANGLE, PAPER, SYMBOL, matches_printed

__all__ = ["ReproductionResult", "run_pipeline", "gradient_path", "compare_with_paper", "inconsistency_notes"]

#: Coded term of the BBD model -> the paper's name of it (A = S5, B = S6, C = S7).
TERM_SYMBOL = {"A": "S5", "B": "S6", "C": "S7", "A:B": "S5S6", "A:C": "S5S7", "B:C": "S6S7", "A^2": "S5^2",
               "B^2": "S6^2", "C^2": "S7^2"}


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


def run_pipeline(seed: int = 0, n_starts: int = 50, n_iso: int = 2000) -> ReproductionResult:
    """Compute the paper's Tables 3, 4, 6, Eq. 6 and the optimum from the bundled input tables.

    Parameters
    ----------
    seed : int
        Seed of the target optimiser's random starts.
    n_starts : int
        Number of optimiser starts.
    n_iso : int
        Number of sampled points of the iso-surface (the solution set).

    Returns
    -------
    ReproductionResult
        The fitted results, the comparison tables and the notes; ``elapsed_s`` is the pipeline's time.
    """
    t0 = time.perf_counter()
    levels = paper_data.pb_levels_used()
    pb = analyze_pb_table(paper_data.load_table2_pb(), paper_data.factors_from_levels(levels), "repose_angle")
    asc = ascent_table(paper_data.load_table4_ascent(), BBD_NAMES, "repose_angle", MEASURED_REPOSE_ANGLE)
    gpath = gradient_path(pb)
    bbd = paper_data.load_table5_bbd()
    rsm = fit_quadratic_table(bbd, paper_data.bbd_factors(bbd), "repose_angle")
    opt = optimize_target(rsm, MEASURED_REPOSE_ANGLE, n_starts=n_starts, n_iso=n_iso, seed=seed)
    ppoint = np.array([float(PAPER["optimum"][n]) for n in BBD_NAMES])
    pp, pse = rsm.predict(ppoint, return_se=True)
    comp = compare_with_paper(pb, asc, rsm, opt, float(pp))
    notes = inconsistency_notes(pb, rsm, opt, levels, comp, float(pp))
    return ReproductionResult(pb=pb, ascent=asc, rsm=rsm, optimum=opt, paper_point_predicted=float(pp),
                              paper_point_se=float(pse), levels=levels, gradient_path=gpath, comparisons=comp,
                              notes=notes, seed=seed, elapsed_s=time.perf_counter() - t0)


def gradient_path(pb: ScreeningResult) -> pd.DataFrame:
    """What the classical steepest-ascent recipe proposes (not in the paper).

    Start at the PB centre and move along the first-order gradient of S5, S6, S7 (coded units of the PB box,
    0.25 per step) towards the target; the other factors stay at their centre.

    Parameters
    ----------
    pb : ScreeningResult
        The screening of Table 2.

    Returns
    -------
    pandas.DataFrame
        One row per step (index ``step``): natural values, ``coded_NAME`` and ``first_order_prediction``.
    """
    pf = [f for f in pb.factors if f.name in BBD_NAMES]
    g = pb.params[BBD_NAMES].to_numpy()
    b0 = float(pb.params["Intercept"])
    gp = steepest_path_from_gradient(g, pf, step=0.25, n_steps=6, target=MEASURED_REPOSE_ANGLE,
                                     predicted_at_origin=b0)
    gpath = pd.DataFrame(gp.natural.values, columns=BBD_NAMES, index=pd.Index(gp.run.values, name="step"))
    for i, n in enumerate(BBD_NAMES):
        gpath[f"coded_{n}"] = gp.coded.values[:, i]
    gpath["first_order_prediction"] = b0 + gp.coded.values @ g
    return gpath


# ----------------------------------------------------------------------------------- comparison
def _row(quantity, value, printed, fmt="{:.4g}"):
    """One comparison row: quantity, reproduced value, printed value, difference and match."""
    m = matches_printed(value, printed)
    if printed is None or printed.startswith("<"):
        diff = np.nan
    else:
        diff = value - float(printed)
    return {"quantity": quantity, "reproduced": value, "paper": printed if printed is not None else "",
            "difference": diff, "match": "" if m is None else ("yes" if m else "**NO**")}


def compare_with_paper(pb: ScreeningResult, asc: pd.DataFrame, rsm: QuadraticRSM, opt: TargetSolution,
                       paper_point_predicted: float) -> dict:
    """Every reproduced number beside the printed one.

    Parameters
    ----------
    pb, asc, rsm, opt
        The screening, the ascent table, the BBD model and the target solution.
    paper_point_predicted : float
        The model's prediction at the paper's optimum.

    Returns
    -------
    dict
        ``table3``, ``table4``, ``table6``, ``fit``, ``eq6``, ``optimum`` -> DataFrame(quantity, reproduced,
        paper, difference, match).
    """
    return {"table3": _compare_table3(pb), "table4": _compare_table4(asc), "table6": _compare_table6(rsm),
            "fit": _compare_fit(rsm), "eq6": _compare_eq6(rsm),
            "optimum": _compare_optimum(opt, paper_point_predicted)}


def _compare_table3(pb: ScreeningResult) -> pd.DataFrame:
    """SS, F and p of every PB factor against Table 3."""
    rows = []
    for name, (ss, F, p) in PAPER["table3"].items():
        e = pb.effects.loc[name]
        lab = f"{SYMBOL[name]} {name}"
        rows += [_row(f"{lab} SS", e["ss"], ss), _row(f"{lab} F", e["F"], F), _row(f"{lab} p", e["p"], p)]
    return pd.DataFrame(rows)


def _compare_table4(asc: pd.DataFrame) -> pd.DataFrame:
    """The relative error of every ascent run against Table 4."""
    rows = []
    for (run, r), printed in zip(asc.iterrows(), PAPER["table4_relative_error"]):
        rows.append(_row(f"run {run} relative error (%)", r["relative_error_percent"], printed))
    return pd.DataFrame(rows)


def _compare_table6(rsm: QuadraticRSM) -> pd.DataFrame:
    """Every printed cell of the BBD ANOVA (Table 6)."""
    rows = []
    for src, vals in PAPER["table6"].items():
        for col, printed in zip(["ss", "df", "ms", "F", "p"], vals):
            if printed is None:
                continue
            rows.append(_row(f"{TERM_SYMBOL.get(src, src)} {col}", float(rsm.anova.loc[src, col]), printed))
    return pd.DataFrame(rows)


def _compare_fit(rsm: QuadraticRSM) -> pd.DataFrame:
    """R^2, adjusted R^2 and C.V. against the paper, with the fit statistics it does not print."""
    rows = [_row("R^2", rsm.r2, PAPER["fit"]["r2"]), _row("adjusted R^2", rsm.adj_r2, PAPER["fit"]["adj_r2"]),
            _row("C.V. %", rsm.cv_percent, PAPER["fit"]["cv_percent"]),
            _row("predicted R^2 (not printed)", rsm.pred_r2, None),
            _row("adequate precision (not printed)", rsm.adeq_precision, None),
            _row("lack-of-fit p (printed in Table 6, not discussed)", rsm.lack_of_fit["p"], "0.009")]
    return pd.DataFrame(rows)


def _compare_eq6(rsm: QuadraticRSM) -> pd.DataFrame:
    """The coded coefficients against Eq. 6."""
    rows = [_row(f"{TERM_SYMBOL.get(t, t)} ({t})", float(rsm.params[t]), v) for t, v in PAPER["eq6"].items()]
    return pd.DataFrame(rows)


def _verification_error_percent() -> float:
    """The paper's verification relative error recomputed from its printed 25.48 and the measured 25.34."""
    v = PAPER["verification"]
    return 100 * abs(float(v["simulated_mean"]) - MEASURED_REPOSE_ANGLE) / MEASURED_REPOSE_ANGLE


def _compare_optimum(opt: TargetSolution, pp: float) -> pd.DataFrame:
    """The paper's optimum: its prediction, whether it lies in each solution range, the verification error."""
    rows = [_row("predicted repose angle at the paper's optimum (deg)", pp, None),
            _row("  difference from the 25.34 target (deg)", pp - MEASURED_REPOSE_ANGLE, None)]
    for n in BBD_NAMES:
        lo, hi = opt.ranges.get(n, (np.nan, np.nan))
        inside = lo - 1e-9 <= float(PAPER["optimum"][n]) <= hi + 1e-9
        rows.append({"quantity": f"{SYMBOL[n]} {n}: paper optimum inside solution range [{lo:.4g}, {hi:.4g}]",
                     "reproduced": float(PAPER["optimum"][n]), "paper": PAPER["optimum"][n], "difference": 0.0,
                     "match": "yes" if inside else "**NO**"})
    rows.append(_row("verification relative error (%) from 25.48 vs 25.34", _verification_error_percent(),
                     PAPER["verification"]["relative_error_percent"]))
    return pd.DataFrame(rows)


# ----------------------------------------------------------------------------------- notes
def inconsistency_notes(pb: ScreeningResult, rsm: QuadraticRSM, opt: TargetSolution, levels: xr.Dataset,
                        comp: dict, pp: float) -> list[str]:
    """The places where the paper is inconsistent or silent, one sentence each.

    Parameters
    ----------
    pb, rsm, opt
        The screening, the BBD model and the target solution.
    levels : xarray.Dataset
        Table 1's levels beside those Table 2 uses (:func:`surrogate.paper_data.pb_levels_used`).
    comp : dict
        The comparison tables (:func:`compare_with_paper`).
    pp : float
        The model's prediction at the paper's optimum.

    Returns
    -------
    list of str
        The notes: levels, screening, ascent, response surface, optimum.
    """
    return (_notes_levels(levels) + _notes_screening(pb, comp["table3"]) + _notes_ascent(comp["table4"])
            + _notes_response_surface(rsm) + _notes_optimum(opt, pp))


def _notes_levels(levels: xr.Dataset) -> list[str]:
    """Factors whose Table 1 levels differ from those Table 2 uses."""
    notes = []
    d = levels.sel(factor=levels.factor.values[levels.differs.values])
    for n in d.factor.values:
        r = d.sel(factor=n)
        notes.append(f"Table 1 vs Table 2 levels: {str(r.symbol.values)} ({n}) is printed as "
                     f"{float(r.low_table1):g}-{float(r.high_table1):g} in Table 1 but Table 2 uses "
                     f"{float(r.low):g}/{float(r.high):g}; the analysis codes Table 2's levels (with Table 1's, the "
                     "PB runs are not two-level points).")
    return notes


def _notes_screening(pb: ScreeningResult, t3: pd.DataFrame) -> list[str]:
    """Table 3 reproduced or not, and the curvature test the paper does not report."""
    notes = []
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
                 f"{c['mean_factorial']:.2f}, F {c['F']:.3g}, p {c['p']:.2f}: no evidence of curvature over the "
                 "PB box.")
    return notes


def _notes_ascent(t4: pd.DataFrame) -> list[str]:
    """Table 4's rounded relative errors and the text naming the wrong factors."""
    notes = []
    bad4 = t4[t4["match"] != "yes"]
    if len(bad4):
        notes.append("Table 4 relative errors: printed " + ", ".join(f"{p}" for p in bad4.paper)
                     + " but |y - 25.34| / 25.34 gives " + ", ".join(f"{v:.2f}" for v in bad4.reproduced)
                     + " (runs " + ", ".join(q.split()[1] for q in bad4.quantity)
                     + "): these printed values are rounded to one decimal; run 3 remains the best run.")
    notes.append("Text vs Table 4: the text says the steepest ascent concerns S1, S2, S3, but Table 4 (and the "
                 "screening result) vary S5, S6, S7.")
    return notes


def _notes_response_surface(rsm: QuadraticRSM) -> list[str]:
    """Lack of fit, predicted R^2 and the canonical analysis, none of which the paper discusses."""
    notes = []
    lof = rsm.lack_of_fit
    notes.append(f"Lack of fit is significant: F {lof['F']:.2f}, p {lof['p']:.3f} (Table 6 prints it, the text "
                 "does not discuss it): the quadratic model misses systematic variation relative to the very "
                 f"small pure error (MS {rsm.pure_error['ms']:.3f} from 5 centre replicates).")
    if rsm.adj_r2 - rsm.pred_r2 > 0.2:
        notes.append(f"Predicted R^2 = {rsm.pred_r2:.3f} (PRESS {rsm.press:.2f}) is more than 0.2 below the "
                     f"adjusted R^2 {rsm.adj_r2:.4f}; Design-Expert flags this gap (not reported in the paper).")
    cn = rsm.canonical
    outside = bool(np.any(np.abs(cn["stationary_coded"]) > 1))
    notes.append(f"Canonical analysis (not in the paper): the stationary point is a {cn['kind']} at coded "
                 + ", ".join(f"{x:.2f}" for x in cn["stationary_coded"])
                 + (" (outside the design box)" if outside else "") + "; eigenvalues "
                 + ", ".join(f"{x:.3f}" for x in cn["eigenvalues"]) + ".")
    return notes


def _notes_optimum(opt: TargetSolution, pp: float) -> list[str]:
    """The optimum is one of many; where the paper's point sits; the verification's and S3's rounding."""
    notes = []
    notes.append(f"The optimum is not unique: every point of the iso-surface predicted = 25.34 inside the box is a "
                 f"solution ({len(opt.iso_points)} sampled); ranges on it: "
                 + "; ".join(f"{SYMBOL[n]} {a:.3f}-{b:.3f}" for n, (a, b) in opt.ranges.items())
                 + f". The paper's point predicts {pp:.2f} (its three printed decimals are rounded), i.e. it lies on "
                 "this surface to within rounding; it is one choice among many.")
    if "friction_pp" in opt.extreme_points:
        e = dict(zip(opt.factor_names, opt.extreme_points["friction_pp"]["max"]))
        notes.append("The paper's point sits near the end of the solution set with the largest S6 friction_pp: the "
                     "maximum S6 on the iso-surface is " + f"{e['friction_pp']:.4f} at S5 {e['friction_pw']:.4f}, "
                     f"S7 {e['rolling_friction_pp']:.4f} (paper: S6 0.424, S5 0.310, S7 0.085); the paper does not "
                     "say why this solution was chosen.")
    v = PAPER["verification"]
    re = _verification_error_percent()
    if not matches_printed(re, v["relative_error_percent"]):
        notes.append(f"Verification: (25.48 - 25.34) / 25.34 = {re:.2f} %, printed as "
                     f"{v['relative_error_percent']} %.")
    notes.append("Table 2's centre level of S3 is printed as 29.80 MPa, the midpoint of 9.88 and 49.80 is 29.84 "
                 "(coded -0.002); the analysis treats it as the centre.")
    return notes
