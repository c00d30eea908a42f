"""Plackett-Burman (two-level) screening: main-effects model, ANOVA, effects ranking, curvature.

``analyze_pb(natural, y, factors) -> ScreeningResult`` (or ``analyze_pb_table(table,
factors, response)`` from a DataFrame / Dataset / mapping).  Settings are in natural units;
they are coded with each factor's low/high (-1/+1).  Each run must be a two-level
factorial point (every coded level within ``level_tol`` of -1 or +1) or a centre point
(every coded level within ``level_tol`` of 0); levels are then snapped to the nominal
-1/0/+1 (printed tables round the centre, e.g. Young's modulus 29.80 for 29.84 MPa).

Model and ANOVA (Design-Expert conventions):

* main-effects model ``y = b0 + sum_i b_i x_i`` fitted by OLS over all runs; the
  *effect* of a factor is ``2 b_i`` (mean at high minus mean at low);
* partial (Type III) sum of squares per factor, each on 1 df, tested against the
  residual mean square;
* ``curvature="pooled"`` (default, as in Tao et al. 2023 Table 3): the centre points'
  curvature stays in the residual; ``curvature="separate"``: a curvature term (centre-point
  indicator) is added to the model, as Design-Expert does when it "adjusts for curvature";
* ``.curvature``: the centre-point curvature test, ``SS = nF nC (ybar_F - ybar_C)^2 / (nF + nC)``
  on 1 df, tested against the residual of the model that includes the curvature term
  (i.e. pure error when every design column is a factor).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import pandas as pd
from scipy import stats

from .coding import Factor, to_coded
from .jsonable import jsonable
from .rsm import row_labels, table_columns, table_to_arrays

#: fewer residual degrees of freedom than this and the F tests get a warning
MIN_RESIDUAL_DF = 3

__all__ = ["ScreeningResult", "analyze_pb", "analyze_pb_table"]


def _stars(p):
    return "**" if p < 0.01 else ("*" if p < 0.05 else "")


@dataclass
class ScreeningResult:
    """Result of :func:`analyze_pb`.

    effects : DataFrame indexed by factor: coef (coded), coef_se, effect (= 2 coef), ss, percent
        (contribution to the corrected total SS), F, p, significance (``**`` p<0.01,
        ``*`` p<0.05), rank (1 = largest |effect|).
    anova : DataFrame (ss, df, ms, F, p) with rows Model, each factor, [Curvature],
        Residual, [Lack of Fit], Pure Error, Cor Total.
    curvature : dict ss, df, F, p, coef (centre mean minus factorial mean), mean_factorial,
        mean_centre, n_factorial, n_centre.
    params, params_natural : main-effects model coefficients (coded; natural units).
    r2, adj_r2, pred_r2, press, std_dev, mean, cv_percent, adeq_precision : Design-Expert fit
        statistics (with a curvature term, R^2 and adjusted R^2 leave its SS out of the total).
    """

    factors: list
    response: str
    coded_runs: np.ndarray
    y: np.ndarray
    effects: pd.DataFrame
    anova: pd.DataFrame
    curvature: dict
    curvature_mode: str
    snapped: float
    params: pd.Series = None
    params_natural: pd.Series = None
    r2: float = np.nan
    adj_r2: float = np.nan
    pred_r2: float = np.nan
    press: float = np.nan
    std_dev: float = np.nan
    mean: float = np.nan
    cv_percent: float = np.nan
    adeq_precision: float = np.nan
    warnings: list = field(default_factory=list)

    @property
    def significant(self) -> list[str]:
        """Factors with p < 0.05, most significant first."""
        e = self.effects
        return list(e[e["p"] < 0.05].sort_values("p").index)

    def to_dataset(self):
        """Effects (dim ``factor``) and ANOVA (dim ``source``) as an xarray Dataset; curvature test in attrs."""
        import xarray as xr

        e, an = self.effects, self.anova
        ds = xr.Dataset(
            {**{c: ("factor", e[c].to_numpy(float)) for c in ("coef", "coef_se", "effect", "ss", "percent", "F", "p")},
             **{f"anova_{c}": ("source", an[c].to_numpy(float)) for c in ("ss", "df", "ms", "F", "p")}},
            coords={"factor": list(e.index), "rank": ("factor", e["rank"].to_numpy(int)), "source": list(an.index),
                    "low": ("factor", [f.low for f in self.factors]),
                    "high": ("factor", [f.high for f in self.factors]),
                    "units": ("factor", [f.units for f in self.factors])})
        ds["coef"].attrs["description"] = "main-effect coefficient in coded units (half the effect)"
        ds["effect"].attrs["description"] = "mean response at high minus mean at low"
        ds.attrs.update(response=self.response, n_runs=int(len(self.y)), curvature_mode=self.curvature_mode,
                        **{f"curvature_{k}": float(v) for k, v in self.curvature.items()},
                        r2=self.r2, adj_r2=self.adj_r2, pred_r2=self.pred_r2,
                        analysis="two-level main-effects model, partial sums of squares")
        return ds

    def to_dict(self) -> dict:
        """JSON-ready dict (NaN -> None) with the keys of ``demcal screen --json``:
        ``effects`` {name: {coef, effect, ss, percent, F, p, rank}}, ``anova`` (list of rows
        ``{source, ss, df, ms, F, p}``), ``curvature`` {ss, df, F, p, ...}, ``significant``."""
        eff = {n: {k: row[k] for k in ("coef", "coef_se", "effect", "ss", "percent", "F", "p", "rank")}
               for n, row in self.effects.iterrows()}
        return jsonable({
            "response": self.response, "n_runs": int(len(self.y)), "curvature_mode": self.curvature_mode,
            "factors": {f.name: {"low": f.low, "high": f.high, "units": f.units} for f in self.factors},
            "effects": eff,
            "anova": [{"source": src, **{k: row[k] for k in ("ss", "df", "ms", "F", "p")}}
                      for src, row in self.anova.iterrows()],
            "curvature": dict(self.curvature),
            "coefficients": dict(self.params.items()), "coefficients_natural": dict(self.params_natural.items()),
            **{k: getattr(self, k) for k in ("r2", "adj_r2", "pred_r2", "std_dev", "mean", "cv_percent",
                                             "adeq_precision")},
            "significant": self.significant,
            "warnings": list(self.warnings),
        })

    def summary(self) -> str:
        lines = [f"Plackett-Burman screening of {self.response!r}: {len(self.y)} runs "
                 f"({self.curvature['n_factorial']} factorial, {self.curvature['n_centre']} centre), "
                 f"curvature {self.curvature_mode}", "", "Effects (coded: -1/+1 = low/high)"]
        lines.append(self.effects.to_string(float_format=lambda v: f"{v:.4g}"))
        lines += ["", "ANOVA (partial sums of squares)", self.anova.to_string(float_format=lambda v: f"{v:.4g}")]
        lines += ["", f"R^2 {self.r2:.4f}  Adj R^2 {self.adj_r2:.4f}  Pred R^2 {self.pred_r2:.4f}  "
                      f"Adeq precision {self.adeq_precision:.3f}  C.V. % {self.cv_percent:.3g}"]
        c = self.curvature
        lines += ["", f"Curvature: SS {c['ss']:.4g} (1 df), F {c['F']:.4g}, p {c['p']:.4g}; "
                      f"mean factorial {c['mean_factorial']:.4g}, mean centre {c['mean_centre']:.4g}"]
        lines += [f"WARNING: {w}" for w in self.warnings]
        if self.snapped > 1e-12:
            lines.append(f"(levels snapped to nominal -1/0/+1; largest adjustment {self.snapped:.3g} coded units)")
        return "\n".join(lines)


def _not_two_level(X, C, factors, bad, tol, labels) -> str:
    """The one-line message for the runs ``bad`` that are neither factorial nor centre points, naming the
    factor and value at fault in the first of them."""
    i = int(bad[0])
    name = labels[i] if labels is not None else f"run {i + 1}"
    more = f" (and {bad.size - 1} more run{'s' if bad.size > 2 else ''})" if bad.size > 1 else ""
    off = np.minimum(np.abs(np.abs(C[i]) - 1), np.abs(C[i]))
    f = lambda j: f"{factors[j].name} = {X[i, j]:g}"  # noqa: E731
    if off.max() > tol:  # a value at none of the three levels
        j = int(np.argmax(off))
        return (f"{name}{more} is neither a two-level factorial point nor a centre point: {f(j)} is not at its "
                f"low {factors[j].low:g}, high {factors[j].high:g} or centre {factors[j].centre:g}")
    # every value at low, high or centre, but centre and low/high mixed in one run: a three-level design
    at_centre = np.flatnonzero(np.abs(C[i]) <= tol)
    at_level = np.flatnonzero(np.abs(C[i]) > tol)
    return (f"{name}{more} has {', '.join(f(j) for j in at_centre[:3])} at the centre while "
            f"{', '.join(f(j) for j in at_level[:2])} {'is' if at_level.size == 1 else 'are'} at low/high: a "
            "screening run has every factor at its low or high level (or all at the centre); this does not look "
            "like a two-level design (a Box-Behnken or other three-level design is analysed with demcal rsm)")


def _partial_ss(M, y, cols):
    beta, *_ = np.linalg.lstsq(M, y, rcond=None)
    sse = float(((y - M @ beta) ** 2).sum())
    out = []
    for j in cols:
        Mr = np.delete(M, j, axis=1)
        br, *_ = np.linalg.lstsq(Mr, y, rcond=None)
        out.append(float(((y - Mr @ br) ** 2).sum()) - sse)
    return beta, sse, out


def analyze_pb(natural, y, factors: Sequence[Factor], *, response: str = "y", curvature: str = "pooled",
               level_tol: float = 0.05, labels=None) -> ScreeningResult:
    """Main-effects analysis of a two-level screening design (see module docstring).

    Steps: check the arrays (:func:`_check_arrays`), code and snap the levels (:func:`_snap_levels`), the
    main-effects matrix (:func:`_main_effects_matrix`), OLS with partial sums of squares, the curvature test
    (:func:`_curvature_test`), the ANOVA and effects tables (:func:`_anova_table`, :func:`_effects_table`),
    the fit statistics (:func:`_fit_statistics`) and the natural-unit coefficients.

    Parameters
    ----------
    natural : array_like
        Settings (runs, k) in natural units.
    y : array_like
        Responses (runs,).
    factors : sequence of Factor
        The k factors (their low/high are coded -1/+1).
    response : str
        Name of the response.
    curvature : {"pooled", "separate"}
        Leave the centre-point curvature in the residual, or make it a model term.
    level_tol : float
        Largest distance (coded) of a level from -1/0/+1.
    labels : sequence of str, optional
        A name per run for messages (``run 8``; default ``run 1``, ``run 2``, ... in row order).

    Returns
    -------
    ScreeningResult
        Effects, ANOVA, curvature test, coefficients and fit statistics.
    """
    factors = list(factors)
    if curvature not in ("pooled", "separate"):
        raise ValueError(f"curvature must be 'pooled' or 'separate', got {curvature!r}")
    X, y = _check_arrays(natural, y, factors)
    Cs, fact, cent, snapped = _snap_levels(X, factors, level_tol, labels)
    k, n = len(factors), len(y)
    Mf = _main_effects_matrix(Cs, fact, k)
    sst = float(((y - y.mean()) ** 2).sum())
    M = np.column_stack([Mf, cent.astype(float)]) if (curvature == "separate" and int(cent.sum()) > 0) else Mf
    has_curvature_term = M.shape[1] > k + 1
    beta, sse, ss = _partial_ss(M, y, range(1, M.shape[1]))
    df_res = n - M.shape[1]
    mse = sse / df_res if df_res > 0 else np.nan
    curv = _curvature_test(y, Mf, fact, cent)
    ss_model = sst - sse - (ss[-1] if has_curvature_term else 0.0)
    names = [f.name for f in factors]
    anova = _anova_table(names, ss, ss_model, sse, sst, df_res, mse, _pure_error(Cs, y), n, has_curvature_term)
    XtX_inv = np.linalg.pinv(M.T @ M)
    effects = _effects_table(names, beta, ss, sst, XtX_inv, mse, df_res)
    stats_ = _fit_statistics(M, y, beta, XtX_inv, mse, ss_model, sst, ss[-1] if has_curvature_term else 0.0,
                             has_curvature_term)
    c = np.array([f.centre for f in factors])
    hr = np.array([f.half_range for f in factors])
    b_nat = np.concatenate([[beta[0] - np.sum(beta[1:1 + k] * c / hr)], beta[1:1 + k] / hr])
    curv["coef"] = float(beta[-1]) if has_curvature_term else float(curv["mean_centre"] - curv["mean_factorial"])
    warn = []
    if df_res < MIN_RESIDUAL_DF:
        warn.append(f"only {df_res} residual degree(s) of freedom ({n} runs, {M.shape[1] - 1} model terms): "
                    f"F and p are unreliable; add runs or centre points (>= {MIN_RESIDUAL_DF} residual df)")
    return ScreeningResult(factors=factors, response=response, coded_runs=Cs, y=y, effects=effects, anova=anova,
                           curvature=curv, curvature_mode=curvature, snapped=snapped, warnings=warn,
                           params=pd.Series(beta[:1 + k], index=["Intercept"] + names),
                           params_natural=pd.Series(b_nat, index=["Intercept"] + names), **stats_)


def _check_arrays(natural, y, factors: list) -> tuple[np.ndarray, np.ndarray]:
    """The settings (runs, k) and responses (runs,) as float arrays, refused unless finite and matching.

    Parameters
    ----------
    natural, y, factors
        As :func:`analyze_pb`.

    Returns
    -------
    tuple of numpy.ndarray
        ``(X, y)``.
    """
    X = np.asarray(natural, dtype=float)
    y = np.asarray(y, dtype=float).ravel()
    if X.ndim != 2 or X.shape[1] != len(factors) or X.shape[0] != y.size:
        raise ValueError(f"expected natural settings (runs, {len(factors)}) and {X.shape[0]} responses, "
                         f"got shapes {X.shape} and {y.shape}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(y))):
        raise ValueError("design settings and responses must be finite numbers (no missing values)")
    return X, y


def _snap_levels(X: np.ndarray, factors: list, level_tol: float, labels):
    """Code the settings and snap them to -1/+1 (factorial runs) or 0 (centre runs); refuse any other run.

    Parameters
    ----------
    X : numpy.ndarray
        Natural settings (runs, k).
    factors, level_tol, labels
        As :func:`analyze_pb`.

    Returns
    -------
    tuple
        ``(snapped coded runs, factorial-run mask, centre-run mask, largest adjustment)``.
    """
    C = to_coded(X, factors)
    fact = np.all(np.abs(np.abs(C) - 1) <= level_tol, axis=1)
    cent = np.all(np.abs(C) <= level_tol, axis=1)
    bad = np.flatnonzero(~(fact | cent))
    if bad.size:
        raise ValueError(_not_two_level(X, C, factors, bad, level_tol, labels))
    Cs = np.where(cent[:, None], 0.0, np.sign(C))
    snapped = float(np.max(np.abs(Cs - C))) if C.size else 0.0
    return Cs, fact, cent, snapped


def _main_effects_matrix(Cs: np.ndarray, fact: np.ndarray, k: int) -> np.ndarray:
    """The model matrix ``[1, x_1 .. x_k]``; refused with too few factorial runs or a singular design.

    Parameters
    ----------
    Cs : numpy.ndarray
        Snapped coded runs (runs, k).
    fact : numpy.ndarray
        Factorial-run mask.
    k : int
        Number of factors.

    Returns
    -------
    numpy.ndarray
        (runs, k + 1).
    """
    nF = int(fact.sum())
    if nF < k + 1:
        raise ValueError(f"too few factorial runs for {k} main effects: {nF} runs, need at least {k + 1}")
    Mf = np.column_stack([np.ones(len(Cs)), Cs])
    rank = np.linalg.matrix_rank(Mf)
    if rank < k + 1:
        raise ValueError(f"singular design: the {k} main effects are not all estimable (rank {rank - 1}); "
                         "two factor columns are identical or constant")
    return Mf


def _f_test(s: float, d: int, mse: float, df_res: int) -> tuple[float, float]:
    """F and p of a sum of squares ``s`` on ``d`` df against the residual mean square (NaN without one)."""
    if not (df_res > 0 and mse > 0):
        return np.nan, np.nan
    F = (s / d) / mse
    return F, float(stats.f.sf(F, d, df_res))


def _curvature_test(y: np.ndarray, Mf: np.ndarray, fact: np.ndarray, cent: np.ndarray) -> dict:
    """The centre-point curvature test, always against the model that includes the curvature term.

    Parameters
    ----------
    y : numpy.ndarray
        Responses.
    Mf : numpy.ndarray
        The main-effects model matrix.
    fact, cent : numpy.ndarray
        Factorial- and centre-run masks.

    Returns
    -------
    dict
        ss, df, F, p, df_residual, mean_factorial, mean_centre, n_factorial, n_centre.
    """
    n, nF, nC = len(y), int(fact.sum()), int(cent.sum())
    yF, yC = y[fact], y[cent]
    if nC > 0:
        ss_curv = nF * nC * (yF.mean() - yC.mean()) ** 2 / (nF + nC)
        Mc = np.column_stack([Mf, cent.astype(float)])
        bc, *_ = np.linalg.lstsq(Mc, y, rcond=None)
        sse_c = float(((y - Mc @ bc) ** 2).sum())
        df_c = n - Mc.shape[1]
        F_c = ss_curv / (sse_c / df_c) if df_c > 0 and sse_c > 0 else np.nan
        p_c = float(stats.f.sf(F_c, 1, df_c)) if np.isfinite(F_c) else np.nan
    else:
        ss_curv, F_c, p_c, df_c = np.nan, np.nan, np.nan, 0
    return {"ss": float(ss_curv), "df": 1, "F": float(F_c), "p": float(p_c), "df_residual": int(df_c),
            "mean_factorial": float(yF.mean()), "mean_centre": float(yC.mean()) if nC else np.nan,
            "n_factorial": nF, "n_centre": nC}


def _pure_error(Cs: np.ndarray, y: np.ndarray) -> tuple[float, int]:
    """Pure-error sum of squares and degrees of freedom from the replicated runs."""
    _, inv = np.unique(np.round(Cs, 8), axis=0, return_inverse=True)
    inv = np.ravel(inv)
    ss_pe = sum(float(((y[inv == g] - y[inv == g].mean()) ** 2).sum()) for g in np.unique(inv))
    return ss_pe, int(len(y) - len(np.unique(inv)))


def _anova_table(names: list, ss: list, ss_model: float, sse: float, sst: float, df_res: int, mse: float,
                 pure_error: tuple, n: int, has_curvature_term: bool) -> pd.DataFrame:
    """The ANOVA: Model, each factor, [Curvature], Residual, [Lack of Fit], Pure Error, Cor Total.

    Parameters
    ----------
    names : list of str
        The factors.
    ss : list of float
        Partial sums of squares of the model terms (factors, then any curvature term).
    ss_model, sse, sst : float
        Model, residual and corrected total sums of squares.
    df_res : int
        Residual degrees of freedom.
    mse : float
        Residual mean square.
    pure_error : tuple
        ``(ss, df)`` (:func:`_pure_error`).
    n : int
        Number of runs.
    has_curvature_term : bool
        Whether the model has the curvature term.

    Returns
    -------
    pandas.DataFrame
        Columns ss, df, ms, F, p.
    """
    k = len(names)
    rows = {"Model": (ss_model, k, ss_model / k, *_f_test(ss_model, k, mse, df_res))}
    for i, nme in enumerate(names):
        rows[nme] = (ss[i], 1, ss[i], *_f_test(ss[i], 1, mse, df_res))
    if has_curvature_term:
        rows["Curvature"] = (ss[-1], 1, ss[-1], *_f_test(ss[-1], 1, mse, df_res))
    rows["Residual"] = (sse, df_res, mse, np.nan, np.nan)
    ss_pe, df_pe = pure_error
    ms_pe = ss_pe / df_pe if df_pe else np.nan
    df_lof = df_res - df_pe
    if df_lof > 0 and df_pe > 0:
        ss_lof = sse - ss_pe
        F_l = (ss_lof / df_lof) / ms_pe if ms_pe > 0 else np.nan
        rows["Lack of Fit"] = (ss_lof, df_lof, ss_lof / df_lof, F_l,
                               float(stats.f.sf(F_l, df_lof, df_pe)) if np.isfinite(F_l) else np.nan)
    rows["Pure Error"] = (ss_pe, df_pe, ms_pe, np.nan, np.nan)
    rows["Cor Total"] = (sst, n - 1, np.nan, np.nan, np.nan)
    anova = pd.DataFrame.from_dict(rows, orient="index", columns=["ss", "df", "ms", "F", "p"])
    anova["df"] = anova["df"].astype(int)
    return anova


def _effects_table(names: list, beta: np.ndarray, ss: list, sst: float, XtX_inv: np.ndarray, mse: float,
                   df_res: int) -> pd.DataFrame:
    """Per factor: coef, coef_se, effect (= 2 coef), ss, percent of the total, F, p, significance, rank.

    Parameters
    ----------
    names : list of str
        The factors.
    beta : numpy.ndarray
        Coded coefficients (intercept first).
    ss : list of float
        Partial sums of squares.
    sst : float
        Corrected total sum of squares.
    XtX_inv : numpy.ndarray
        ``(M'M)^-1`` of the model matrix.
    mse : float
        Residual mean square.
    df_res : int
        Residual degrees of freedom.

    Returns
    -------
    pandas.DataFrame
        Indexed by factor.
    """
    k = len(names)
    eff_rows = [(beta[1 + i], 2 * beta[1 + i], ss[i], 100 * ss[i] / sst if sst > 0 else np.nan,
                 *_f_test(ss[i], 1, mse, df_res)) for i in range(k)]
    effects = pd.DataFrame(eff_rows, index=names, columns=["coef", "effect", "ss", "percent", "F", "p"])
    se = (np.sqrt(np.maximum(np.diag(XtX_inv) * mse, 0.0)) if np.isfinite(mse)
          else np.full(XtX_inv.shape[0], np.nan))
    effects.insert(1, "coef_se", se[1:1 + k])
    effects["significance"] = [_stars(p) if np.isfinite(p) else "" for p in effects["p"]]
    effects["rank"] = effects["effect"].abs().rank(ascending=False, method="min").astype(int)
    return effects


def _fit_statistics(M: np.ndarray, y: np.ndarray, beta: np.ndarray, XtX_inv: np.ndarray, mse: float,
                    ss_model: float, sst: float, ss_c_term: float, has_curvature_term: bool) -> dict:
    """Design-Expert fit statistics; with a curvature term, R^2 and adjusted R^2 leave its SS out of the total.

    Parameters
    ----------
    M : numpy.ndarray
        The model matrix.
    y, beta : numpy.ndarray
        Responses and coefficients.
    XtX_inv : numpy.ndarray
        ``(M'M)^-1``.
    mse, ss_model, sst : float
        Residual mean square, model and corrected total sums of squares.
    ss_c_term : float
        Sum of squares of the curvature term (0 without one).
    has_curvature_term : bool
        Whether the model has the curvature term.

    Returns
    -------
    dict
        r2, adj_r2, pred_r2, press, std_dev, mean, cv_percent, adeq_precision.
    """
    n = len(y)
    h = np.einsum("ij,jk,ik->i", M, XtX_inv, M)
    resid = y - M @ beta
    fitted = M @ beta
    tot, df_tot = sst - ss_c_term, n - 1 - (1 if has_curvature_term else 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        press = float(np.sum((resid / (1 - h)) ** 2)) if np.all(h < 1 - 1e-10) else np.nan
    std_dev = float(np.sqrt(mse)) if np.isfinite(mse) else np.nan
    return {"r2": ss_model / tot if tot > 0 else np.nan,
            "adj_r2": 1 - mse / (tot / df_tot) if tot > 0 and np.isfinite(mse) else np.nan,
            "pred_r2": 1 - press / sst if sst > 0 and np.isfinite(press) else np.nan, "press": press,
            "std_dev": std_dev, "mean": float(y.mean()),
            "cv_percent": 100 * std_dev / float(y.mean()) if y.mean() != 0 else np.nan,
            "adeq_precision": float(np.ptp(fitted) / np.sqrt(M.shape[1] * mse / n)) if mse > 0 else np.nan}


def analyze_pb_table(table, factors: Sequence[Factor], response: str, **kw) -> ScreeningResult:
    """:func:`analyze_pb` from a DataFrame, an xarray Dataset (dim ``run``) or a mapping of columns."""
    X, y = table_to_arrays(table, factors, response)
    kw.setdefault("labels", row_labels(table_columns(table), len(y)))
    return analyze_pb(X, y, factors, response=response, **kw)
