"""Quadratic (second-order) response-surface models with Design-Expert style ANOVA.

Public API (stable; used by the Bayesian layer as a cheap surrogate):

``fit_quadratic(natural, y, factors) -> QuadraticRSM``
    ``natural`` is an ``(n, k)`` array of factor settings in *natural* units (the
    factors' own units), ``y`` the ``(n,)`` responses and ``factors`` a sequence of
    :class:`surrogate.coding.Factor` giving the natural values at coded -1/+1.
``fit_quadratic_table(table, factors, response) -> QuadraticRSM``
    the same from a pandas DataFrame, an xarray Dataset with a ``run`` dimension
    (one variable per factor) or a mapping of columns.

The model is fitted in *coded* units ``x = (v - centre) / half_range``:

    y = b0 + sum_i b_i x_i + sum_{i<j} b_ij x_i x_j + sum_i b_ii x_i^2

Term names follow Design-Expert / the CLI's JSON: factors are ``A``, ``B``, ``C``...
in the order given, interactions ``A:B``, squares ``A^2``.  Coefficients in natural
units (``coefficients_natural``) use the factor names (``friction_pw``,
``friction_pw:friction_pp``, ``friction_pw^2``, ``Intercept``).

``QuadraticRSM.predict(natural)`` and ``QuadraticRSM.predict_coded(coded)`` take
arrays of shape ``(..., k)`` and return ``(...)``; with ``return_se=True`` they also
return the standard error of the *mean* prediction.  Both are plain numpy
(einsum with the coded ``b0``, ``b``, ``B`` arrays), so they are cheap to call from
an MCMC loop; ``QuadraticRSM.quadratic_form()`` exposes ``(b0, b, B)`` for
re-implementation elsewhere (e.g. in JAX).
"""
from __future__ import annotations

import string
from dataclasses import dataclass, field
from itertools import combinations
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
import statsmodels.api as sm
from scipy import stats

from .coding import Factor, to_coded, to_natural
from .jsonable import jsonable

__all__ = ["QuadraticRSM", "fit_quadratic", "canonical_analysis", "fit_quadratic_table", "term_names", "model_matrix",
           "table_to_arrays"]


def _letters(k: int) -> list[str]:
    if k > 26:
        raise ValueError(f"at most 26 factors are supported, got {k}")
    return list(string.ascii_uppercase[:k])


def term_names(k: int, letters: Sequence[str] | None = None) -> list[str]:
    """Term names in model order: ``Intercept``, linear, two-factor interactions, squares."""
    L = list(letters) if letters is not None else _letters(k)
    return (["Intercept"] + L + [f"{a}:{b}" for a, b in combinations(L, 2)] + [f"{a}^2" for a in L])


def model_matrix(coded) -> np.ndarray:
    """Full quadratic model matrix ``(..., p)`` from coded settings ``(..., k)``."""
    x = np.asarray(coded, dtype=float)
    k = x.shape[-1]
    cols = [np.ones(x.shape[:-1])] + [x[..., i] for i in range(k)]
    cols += [x[..., i] * x[..., j] for i, j in combinations(range(k), 2)]
    cols += [x[..., i] ** 2 for i in range(k)]
    return np.stack(cols, axis=-1)


def shown_units(units) -> str:
    """Units as printed in summaries: nothing where unknown (``-``, empty) or dimensionless (``1``)."""
    u = "" if units is None else str(units).strip()
    return "" if u in ("-", "1") else u


def table_columns(table) -> dict:
    """``{name: array}`` of a DataFrame, an xarray Dataset (variables and coordinates) or a mapping."""
    if hasattr(table, "data_vars") and hasattr(table, "dims"):  # xarray Dataset
        return {v: np.asarray(table[v].values) for v in list(table.data_vars) + list(table.coords)}
    if isinstance(table, pd.DataFrame):
        return {c: table[c].to_numpy() for c in table.columns}
    if isinstance(table, Mapping):
        return {c: np.asarray(v) for c, v in table.items()}
    raise TypeError(f"table must be a pandas DataFrame, xarray Dataset or mapping, got {type(table).__name__}")


def table_to_arrays(table, factors: Sequence[Factor], response: str):
    """Extract ``(natural (n, k), y (n,))`` from a DataFrame / Dataset / mapping, validating cells."""
    names = [f.name for f in factors]
    cols = table_columns(table)
    missing = [c for c in names + [response] if c not in cols]
    if missing:
        raise ValueError(f"column(s) {missing} not found; available columns: {sorted(map(str, cols))}")
    out = []
    for c in names + [response]:
        v = pd.to_numeric(pd.Series(np.ravel(cols[c])), errors="coerce").to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise ValueError(f"column {c!r} has missing or non-numeric value(s) in {describe_rows(cols, bad, v.size)}")
        out.append(v)
    return np.column_stack(out[:-1]), out[-1]


def row_labels(cols, n: int) -> list:
    """A name for each of the ``n`` rows of a table of columns (a dict of arrays) for messages: ``run 8``
    (``run 8 replicate 1`` with a ``replicate`` column) where the table has a ``run`` column of ``n``
    ids, else ``row 3`` (counted from 1)."""
    run = np.ravel(cols["run"]) if "run" in cols else None
    if run is None or run.size != n:
        return [f"row {i + 1}" for i in range(n)]
    rep = np.ravel(cols["replicate"]) if "replicate" in cols else None
    fmt = lambda v: f"{v:g}" if isinstance(v, (float, np.floating)) else str(v)  # noqa: E731
    if rep is not None and rep.size == n:
        return [f"run {fmt(r)} replicate {fmt(q)}" for r, q in zip(run.tolist(), rep.tolist())]
    return [f"run {fmt(r)}" for r in run.tolist()]


def describe_rows(cols, rows, n: int, most: int = 5) -> str:
    """``run 8 replicate 1, run 9 replicate 0``: the rows ``rows`` (indices) of a table of ``n`` rows (the
    first ``most``; see :func:`row_labels`)."""
    labels = row_labels(cols, n)
    rows = [int(i) for i in rows]
    text = ", ".join(labels[i] for i in rows[:most])
    return text + (f" and {len(rows) - most} more" if len(rows) > most else "")


def _pure_error(coded: np.ndarray, y: np.ndarray, decimals: int = 8):
    """Pure-error SS and df from groups of identical design points."""
    keys = np.round(coded, decimals)
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = np.ravel(inv)
    ss, df = 0.0, 0
    for g in np.unique(inv):
        yg = y[inv == g]
        ss += float(((yg - yg.mean()) ** 2).sum())
        df += yg.size - 1
    return ss, df


def _f_p(ms_num, ms_den, df_num, df_den):
    if df_num <= 0 or df_den <= 0 or not np.isfinite(ms_den) or ms_den <= 0:
        return np.nan, np.nan
    F = ms_num / ms_den
    return F, float(stats.f.sf(F, df_num, df_den))


def _natural_transform(factors: Sequence[Factor]) -> np.ndarray:
    """Matrix T with beta_natural = T @ beta_coded (same term order, natural monomials)."""
    k = len(factors)
    a = np.array([1.0 / f.half_range for f in factors])  # x = a v + d
    d = np.array([-f.centre / f.half_range for f in factors])
    pairs = list(combinations(range(k), 2))
    p = 1 + 2 * k + len(pairs)
    lin = lambda i: 1 + i
    inter = {pr: 1 + k + n for n, pr in enumerate(pairs)}
    sq = lambda i: 1 + k + len(pairs) + i
    T = np.zeros((p, p))
    T[0, 0] = 1.0
    for i in range(k):  # b_i x_i
        T[lin(i), lin(i)] += a[i]
        T[0, lin(i)] += d[i]
    for (i, j), c in inter.items():  # b_ij x_i x_j
        T[c, c] += a[i] * a[j]
        T[lin(i), c] += a[i] * d[j]
        T[lin(j), c] += d[i] * a[j]
        T[0, c] += d[i] * d[j]
    for i in range(k):  # b_ii x_i^2
        T[sq(i), sq(i)] += a[i] ** 2
        T[lin(i), sq(i)] += 2 * a[i] * d[i]
        T[0, sq(i)] += d[i] ** 2
    return T


@dataclass
class QuadraticRSM:
    """A fitted second-order response surface (see module docstring for conventions).

    Attributes
    ----------
    factors : list of Factor, in model order (A, B, C, ...).
    terms : coded term names (``Intercept``, ``A``, ``A:B``, ``A^2`` ...).
    params, bse : pandas Series of coded coefficients and standard errors.
    params_natural, bse_natural : the same in natural units (index: natural term names).
    anova : DataFrame (index: Model, each term, Residual, Lack of Fit, Pure Error, Cor Total;
        columns ss, df, ms, F, p) with partial (Type III) sums of squares per term.
    r2, adj_r2, pred_r2, press, cv_percent, adeq_precision, std_dev, mean : fit statistics.
    lack_of_fit : dict ss, df, ms, F, p;  pure_error : dict ss, df, ms.
    canonical : dict stationary_coded, stationary_natural, predicted, eigenvalues, eigenvectors, kind
        (see :func:`canonical_analysis`).
    """

    factors: list
    response: str
    natural_runs: np.ndarray
    coded_runs: np.ndarray
    y: np.ndarray
    terms: list
    params: pd.Series
    bse: pd.Series
    cov: np.ndarray
    params_natural: pd.Series
    bse_natural: pd.Series
    anova: pd.DataFrame
    fitted: np.ndarray
    resid: np.ndarray
    leverage: np.ndarray
    r2: float
    adj_r2: float
    pred_r2: float
    press: float
    cv_percent: float
    adeq_precision: float
    std_dev: float
    mean: float
    lack_of_fit: dict
    pure_error: dict
    canonical: dict
    model_F: float
    model_p: float
    _b0: float = field(repr=False, default=0.0)
    _b: np.ndarray = field(repr=False, default=None)
    _B: np.ndarray = field(repr=False, default=None)
    response_units: str = ""

    # ------------------------------------------------------------------ prediction
    @property
    def k(self) -> int:
        return len(self.factors)

    @property
    def factor_names(self) -> list[str]:
        return [f.name for f in self.factors]

    def quadratic_form(self):
        """``(b0, b, B)`` in coded units with ``y = b0 + b @ x + x @ B @ x`` (B symmetric)."""
        return self._b0, self._b.copy(), self._B.copy()

    def _check(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.ndim == 0 or x.shape[-1] != self.k:
            raise ValueError(f"expected an array with last axis of length {self.k} ({self.factor_names}), "
                             f"got shape {x.shape}")
        return x

    def predict_coded(self, coded, return_se: bool = False):
        """Predicted mean response at coded settings ``(..., k)``; optionally its standard error."""
        x = self._check(coded)
        yhat = self._b0 + x @ self._b + np.einsum("...i,ij,...j->...", x, self._B, x)
        if not return_se:
            return yhat
        M = model_matrix(x)
        var = np.einsum("...i,ij,...j->...", M, self.cov, M)
        return yhat, np.sqrt(np.maximum(var, 0.0))

    def predict(self, natural, return_se: bool = False):
        """Predicted mean response at natural settings ``(..., k)`` (factors' own units)."""
        return self.predict_coded(to_coded(self._check(natural), self.factors), return_se=return_se)

    def gradient_coded(self, coded) -> np.ndarray:
        """Gradient of the predicted response w.r.t. coded settings, shape ``(..., k)``."""
        x = self._check(coded)
        return self._b + 2.0 * x @ self._B

    # ------------------------------------------------------------------ reporting
    def coefficient_table(self) -> pd.DataFrame:
        """Coded coefficients with standard error, t, p and 95 % CI (df = residual df)."""
        df_r = int(self.anova.loc["Residual", "df"])
        t = self.params / self.bse
        p = 2 * stats.t.sf(np.abs(t), df_r)
        q = stats.t.ppf(0.975, df_r)
        return pd.DataFrame({"coef": self.params, "se": self.bse, "t": t, "p": p,
                             "ci_low": self.params - q * self.bse, "ci_high": self.params + q * self.bse})

    def summary(self) -> str:
        """Plain-text summary: ANOVA, fit statistics, coefficients, canonical analysis."""
        ru = shown_units(self.response_units)
        lines = [f"Quadratic response surface for {self.response!r}{f' ({ru})' if ru else ''}, {len(self.y)} runs",
                 "Factors (coded -1/+1 = natural low/high):"]
        for L, f in zip(_letters(self.k), self.factors):
            lines.append(f"  {L} = {f.name} [{f.low:g}, {f.high:g}] {shown_units(f.units)}".rstrip())
        lines.append("")
        lines.append("ANOVA (partial sums of squares)")
        lines.append(self.anova.to_string(float_format=lambda v: f"{v:.4g}"))
        lines.append("")
        u = f" {ru}" if ru else ""
        lines.append(f"Std. dev. {self.std_dev:.4g}{u}  Mean {self.mean:.4g}{u}  C.V. % {self.cv_percent:.3g}  "
                     f"PRESS {self.press:.4g}")
        lines.append(f"R^2 {self.r2:.4f}  Adj R^2 {self.adj_r2:.4f}  Pred R^2 {self.pred_r2:.4f}  "
                     f"Adeq precision {self.adeq_precision:.3f}")
        lines.append("")
        lines.append("Coefficients (coded units)")
        lines.append(self.coefficient_table().to_string(float_format=lambda v: f"{v:.4g}"))
        lines.append("")
        lines.append("Coefficients (natural units)")
        lines.append(pd.DataFrame({"coef": self.params_natural, "se": self.bse_natural}).to_string(
            float_format=lambda v: f"{v:.6g}"))
        c = self.canonical
        lines.append("")
        lines.append(f"Canonical analysis: stationary point is a {c['kind']}")
        lines.append("  coded   " + ", ".join(f"{v:.4g}" for v in c["stationary_coded"]))
        lines.append("  natural " + ", ".join(f"{n}={v:.4g}"
                                              for n, v in zip(self.factor_names, c["stationary_natural"])))
        lines.append(f"  predicted {c['predicted']:.4g}; eigenvalues "
                     + ", ".join(f"{v:.4g}" for v in c["eigenvalues"]))
        return "\n".join(lines)

    def __str__(self) -> str:  # pragma: no cover - convenience
        return self.summary()

    def to_dataset(self):
        """Coefficients (dim ``term``) and ANOVA (dim ``source``) as an xarray Dataset; statistics in attrs."""
        import xarray as xr

        an = self.anova
        ds = xr.Dataset(
            {"coef_coded": ("term", self.params.to_numpy()), "se_coded": ("term", self.bse.to_numpy()),
             "coef_natural": ("term", self.params_natural.to_numpy()),
             "se_natural": ("term", self.bse_natural.to_numpy()),
             **{f"anova_{c}": ("source", an[c].to_numpy(float)) for c in ("ss", "df", "ms", "F", "p")},
             "stationary_coded": ("factor", self.canonical["stationary_coded"]),
             "stationary_natural": ("factor", self.canonical["stationary_natural"]),
             "eigenvalues": ("eigen", self.canonical["eigenvalues"])},
            coords={"term": self.terms, "natural_term": ("term", list(self.params_natural.index)),
                    "source": list(an.index), "factor": self.factor_names,
                    "low": ("factor", [f.low for f in self.factors]),
                    "high": ("factor", [f.high for f in self.factors]),
                    "units": ("factor", [f.units for f in self.factors])})
        ds["coef_coded"].attrs["description"] = "coefficients in coded units (-1/+1 = low/high)"
        ds["coef_natural"].attrs["description"] = "coefficients in the factors' natural units"
        ds.attrs.update(response=self.response, n_runs=int(len(self.y)), r2=self.r2, adj_r2=self.adj_r2,
                        pred_r2=self.pred_r2, press=self.press, cv_percent=self.cv_percent,
                        adeq_precision=self.adeq_precision, std_dev=self.std_dev, mean=self.mean,
                        stationary_kind=self.canonical["kind"], model="full quadratic, OLS in coded units",
                        coding="; ".join(f"{L}={f.name} [{f.low:g},{f.high:g}]"
                                         for L, f in zip(_letters(self.k), self.factors)))
        return ds

    def to_dict(self) -> dict:
        """JSON-ready dict (NaN -> None) with the keys of ``demcal rsm --json``.

        ``coefficients``/``coefficients_se``: coded, by term name (``A``, ``A:B``, ``A^2``);
        ``coefficients_natural``/``coefficients_natural_se``: by natural term name;
        ``anova``: list of rows ``{source, ss, df, ms, F, p}``; ``stationary_point``:
        ``{coded: {name: x}, natural: {name: v}, kind, eigenvalues, predicted}``.
        """
        c = self.canonical
        names = self.factor_names
        return jsonable({
            "response": self.response, "response_units": self.response_units or None,
            "factors": {L: {"name": f.name, "low": f.low, "high": f.high, "units": f.units}
                        for L, f in zip(_letters(self.k), self.factors)},
            "n_runs": int(len(self.y)),
            "coefficients": dict(self.params.items()),
            "coefficients_se": dict(self.bse.items()),
            "coefficients_natural": dict(self.params_natural.items()),
            "coefficients_natural_se": dict(self.bse_natural.items()),
            "anova": [{"source": src, **{k: row[k] for k in ("ss", "df", "ms", "F", "p")}}
                      for src, row in self.anova.iterrows()],
            "r2": self.r2, "adj_r2": self.adj_r2, "pred_r2": self.pred_r2, "press": self.press,
            "cv_percent": self.cv_percent, "adeq_precision": self.adeq_precision,
            "std_dev": self.std_dev, "mean": self.mean,
            "lack_of_fit": {k: self.lack_of_fit[k] for k in ("ss", "df", "F", "p")},
            "pure_error": {k: self.pure_error[k] for k in ("ss", "df")},
            "stationary_point": {"coded": dict(zip(names, c["stationary_coded"])),
                                 "natural": dict(zip(names, c["stationary_natural"])),
                                 "kind": c["kind"], "eigenvalues": list(c["eigenvalues"]),
                                 "predicted": c["predicted"]},
        })


def canonical_analysis(b0: float, b, B, factors: Sequence[Factor], threshold: float | str = "rsm") -> dict:
    """Canonical analysis of ``y = b0 + b.x + x.B.x`` (coded units), as R's ``rsm::canonical``.

    Eigenvalues of ``B`` are listed in decreasing order.  Eigenvalues with ``|lambda| <
    threshold`` are treated as zero (R ``rsm`` default ``threshold = 0.1 * max|lambda|``,
    selected by ``"rsm"``; ``0`` gives the exact stationary point): the stationary point is
    then the one closest to the design centre, ``xs = -1/2 U diag(1/lambda) U' b`` over the
    remaining eigenvectors, and ``kind`` is ``"ridge"``.  Otherwise ``kind`` is
    ``"maximum"``, ``"minimum"`` or ``"saddle"`` from the signs of the eigenvalues.
    Returns stationary_coded, stationary_natural, predicted, eigenvalues, eigenvectors, kind,
    threshold, n_ignored and stationary_coded_exact (threshold 0; NaN if B is singular).
    """
    b = np.asarray(b, float)
    B = np.asarray(B, float)
    evals, evecs = np.linalg.eigh(B)
    order = np.argsort(evals)[::-1]  # R rsm lists eigenvalues in decreasing order
    evals, evecs = evals[order], evecs[:, order]
    amax = float(np.abs(evals).max()) if evals.size else 0.0
    thr = 0.1 * amax if threshold == "rsm" else float(threshold)
    tiny = 1e-12 * max(1.0, amax)
    active = np.abs(evals) >= max(thr, tiny)
    if not np.any(active):
        xs = np.zeros(len(b))
    else:
        U = evecs[:, active]
        xs = -0.5 * U @ ((U.T @ b) / evals[active])
    try:
        xs_exact = -0.5 * np.linalg.solve(B, b) if np.all(np.abs(evals) > tiny) else np.full(len(b), np.nan)
    except np.linalg.LinAlgError:
        xs_exact = np.full(len(b), np.nan)
    if not np.all(active):
        kind = "ridge"
    elif np.all(evals < 0):
        kind = "maximum"
    elif np.all(evals > 0):
        kind = "minimum"
    else:
        kind = "saddle"
    ys = float(b0 + b @ xs + xs @ B @ xs)
    return {"stationary_coded": xs, "stationary_natural": to_natural(xs, factors), "predicted": ys,
            "eigenvalues": evals, "eigenvectors": evecs, "kind": kind, "threshold": thr,
            "n_ignored": int((~active).sum()), "stationary_coded_exact": xs_exact}


def fit_quadratic(natural, y, factors: Sequence[Factor], response: str = "y",
                  canonical_threshold: float | str = "rsm", response_units: str = "") -> QuadraticRSM:
    """Fit the full quadratic model by OLS in coded units; see :class:`QuadraticRSM`.

    Steps: check the arrays (:func:`_check_arrays`), code them and build the model matrix
    (:func:`_quadratic_design`), OLS, the partial-SS ANOVA with lack of fit (:func:`_anova_table`), the
    fit statistics (:func:`_fit_statistics`), the coded quadratic form and its canonical analysis
    (:func:`_quadratic_form`, :func:`canonical_analysis`), the natural-unit coefficients.

    Parameters
    ----------
    natural : array_like
        Settings (runs, k) in natural units.
    y : array_like
        Responses (runs,).
    factors : sequence of Factor
        The k >= 2 factors, in model order (A, B, C, ...).
    response : str
        Name of the response.
    canonical_threshold : float or "rsm"
        See :func:`canonical_analysis` (default: R ``rsm``'s rule).
    response_units : str
        Units (e.g. ``degree``) printed by :meth:`QuadraticRSM.summary` (nothing when empty).

    Returns
    -------
    QuadraticRSM
        The fitted surface.

    Raises
    ------
    ValueError
        Too few runs (n must exceed the p = (k+1)(k+2)/2 terms, so that a residual exists) or a singular
        design (terms not estimable), or malformed arrays.
    """
    factors = list(factors)
    X, y = _check_arrays(natural, y, factors)
    n, k = X.shape
    C, M, terms = _quadratic_design(X, factors)
    p = M.shape[1]
    res = sm.OLS(y, M).fit()
    beta = np.asarray(res.params)
    cov = np.asarray(res.cov_params())
    bse = np.sqrt(np.diag(cov))
    fitted = M @ beta
    resid = y - fitted
    sse = float(resid @ resid)
    mse = sse / (n - p)
    sst = float(((y - y.mean()) ** 2).sum())
    anova, lack_of_fit, pure_error = _anova_table(M, C, y, terms, sse, sst)
    fit_stats = _fit_statistics(M, y, fitted, resid, sse, sst, mse)
    b0, b, B = _quadratic_form(beta, k)
    canonical = canonical_analysis(b0, b, B, factors, threshold=canonical_threshold)
    T = _natural_transform(factors)
    beta_nat = T @ beta
    cov_nat = T @ cov @ T.T
    nat_terms = term_names(k, [f.name for f in factors])
    return QuadraticRSM(
        factors=factors, response=response, natural_runs=X, coded_runs=C, y=y, terms=terms,
        params=pd.Series(beta, index=terms), bse=pd.Series(bse, index=terms), cov=cov,
        params_natural=pd.Series(beta_nat, index=nat_terms),
        bse_natural=pd.Series(np.sqrt(np.maximum(np.diag(cov_nat), 0)), index=nat_terms),
        anova=anova, fitted=fitted, resid=resid, **fit_stats, lack_of_fit=lack_of_fit, pure_error=pure_error,
        canonical=canonical, model_F=float(anova.loc["Model", "F"]), model_p=float(anova.loc["Model", "p"]),
        _b0=float(b0), _b=b, _B=B, response_units=str(response_units or ""),
    )


def _check_arrays(natural, y, factors: list) -> tuple[np.ndarray, np.ndarray]:
    """The settings (runs, k) and responses (runs,) as float arrays, refused unless finite, matching, k >= 2.

    Parameters
    ----------
    natural, y, factors
        As :func:`fit_quadratic`.

    Returns
    -------
    tuple of numpy.ndarray
        ``(X, y)``.
    """
    X = np.asarray(natural, dtype=float)
    y = np.asarray(y, dtype=float).ravel()
    if X.ndim != 2:
        raise ValueError(f"natural settings must be a 2-D (runs, factors) array, got shape {X.shape}")
    n, k = X.shape
    if k != len(factors):
        raise ValueError(f"{k} factor columns but {len(factors)} factors given")
    if y.size != n:
        raise ValueError(f"{n} runs but {y.size} responses")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(y))):
        raise ValueError("design settings and responses must be finite numbers (no missing values)")
    if k < 2:
        raise ValueError("a quadratic response surface needs at least 2 factors")
    return X, y


def _quadratic_design(X: np.ndarray, factors: list) -> tuple[np.ndarray, np.ndarray, list]:
    """Coded runs, the full quadratic model matrix and its term names; refused if the terms are not estimable.

    Parameters
    ----------
    X : numpy.ndarray
        Natural settings (runs, k).
    factors : list of Factor
        The factors.

    Returns
    -------
    tuple
        ``(coded runs, model matrix (runs, p), term names)``.
    """
    n, k = X.shape
    C = to_coded(X, factors)
    M = model_matrix(C)
    p = M.shape[1]
    if n <= p:
        raise ValueError(f"too few runs for the quadratic model: {n} runs, need more than {p} (terms) for "
                         f"{k} factors")
    rank = np.linalg.matrix_rank(M)
    if rank < p:
        raise ValueError(f"singular design: the quadratic model's {p} terms are not all estimable (rank {rank}); "
                         "a Box-Behnken or central composite design is needed")
    return C, M, term_names(k)


def _anova_table(M: np.ndarray, C: np.ndarray, y: np.ndarray, terms: list, sse: float, sst: float):
    """Partial (Type III) ANOVA: Model, each term, Residual, Lack of Fit, Pure Error, Cor Total.

    Parameters
    ----------
    M : numpy.ndarray
        The model matrix (runs, p).
    C : numpy.ndarray
        Coded runs (replicated points give the pure error).
    y : numpy.ndarray
        Responses.
    terms : list of str
        Term names (``Intercept`` first).
    sse, sst : float
        Residual and corrected total sums of squares.

    Returns
    -------
    tuple
        ``(ANOVA DataFrame (ss, df, ms, F, p), lack_of_fit {ss, df, ms, F, p}, pure_error {ss, df, ms})``.
    """
    n, p = M.shape
    df_res = n - p
    mse = sse / df_res
    ss_model = sst - sse
    rows = {}
    F, pv = _f_p(ss_model / (p - 1), mse, p - 1, df_res)
    rows["Model"] = (ss_model, p - 1, ss_model / (p - 1), F, pv)
    for j in range(1, p):  # partial (Type III) SS: drop one column at a time
        Mr = np.delete(M, j, axis=1)
        br, *_ = np.linalg.lstsq(Mr, y, rcond=None)
        ss_j = float(((y - Mr @ br) ** 2).sum()) - sse
        F, pv = _f_p(ss_j, mse, 1, df_res)
        rows[terms[j]] = (ss_j, 1, ss_j, F, pv)
    rows["Residual"] = (sse, df_res, mse, np.nan, np.nan)
    ss_pe, df_pe = _pure_error(C, y)
    ss_lof, df_lof = sse - ss_pe, df_res - df_pe
    ms_pe = ss_pe / df_pe if df_pe > 0 else np.nan
    ms_lof = ss_lof / df_lof if df_lof > 0 else np.nan
    F_lof, p_lof = _f_p(ms_lof, ms_pe, df_lof, df_pe)
    rows["Lack of Fit"] = (ss_lof, df_lof, ms_lof, F_lof, p_lof)
    rows["Pure Error"] = (ss_pe, df_pe, ms_pe, np.nan, np.nan)
    rows["Cor Total"] = (sst, n - 1, np.nan, np.nan, np.nan)
    anova = pd.DataFrame.from_dict(rows, orient="index", columns=["ss", "df", "ms", "F", "p"])
    anova["df"] = anova["df"].astype(int)
    return (anova, {"ss": ss_lof, "df": int(df_lof), "ms": ms_lof, "F": F_lof, "p": p_lof},
            {"ss": ss_pe, "df": int(df_pe), "ms": ms_pe})


def _fit_statistics(M: np.ndarray, y: np.ndarray, fitted: np.ndarray, resid: np.ndarray, sse: float, sst: float,
                    mse: float) -> dict:
    """Design-Expert fit statistics: leverage, PRESS, R^2 (adjusted, predicted), C.V., adequate precision.

    Parameters
    ----------
    M : numpy.ndarray
        The model matrix (runs, p).
    y, fitted, resid : numpy.ndarray
        Responses, fitted values, residuals.
    sse, sst, mse : float
        Residual and corrected total sums of squares, residual mean square.

    Returns
    -------
    dict
        leverage, r2, adj_r2, pred_r2, press, cv_percent, adeq_precision, std_dev, mean.
    """
    n, p = M.shape
    h = np.einsum("ij,jk,ik->i", M, np.linalg.pinv(M.T @ M), M)
    with np.errstate(divide="ignore", invalid="ignore"):
        press = float(np.sum((resid / (1.0 - h)) ** 2)) if np.all(h < 1 - 1e-10) else np.nan
    r2 = (sst - sse) / sst if sst > 0 else np.nan
    adj_r2 = 1 - (sse / (n - p)) / (sst / (n - 1)) if sst > 0 else np.nan
    pred_r2 = 1 - press / sst if sst > 0 and np.isfinite(press) else np.nan
    std_dev = float(np.sqrt(mse))
    mean = float(y.mean())
    cv = 100 * std_dev / mean if mean != 0 else np.nan
    # Design-Expert adequate precision: range of predictions over the design points
    # divided by the average standard deviation of prediction, sqrt(p * MSE / n).
    adeq = (fitted.max() - fitted.min()) / np.sqrt(p * mse / n) if mse > 0 else np.inf
    return dict(leverage=h, r2=float(r2), adj_r2=float(adj_r2), pred_r2=float(pred_r2), press=press,
                cv_percent=float(cv), adeq_precision=float(adeq), std_dev=std_dev, mean=mean)


def _quadratic_form(beta: np.ndarray, k: int) -> tuple[float, np.ndarray, np.ndarray]:
    """``y = b0 + b.x + x.B.x`` (coded) from the coefficients in term order.

    Parameters
    ----------
    beta : numpy.ndarray
        Coded coefficients: intercept, linear, interactions (``A:B`` ...), squares.
    k : int
        Number of factors.

    Returns
    -------
    tuple
        ``(b0, b (k,), B (k, k) symmetric)``.
    """
    b0 = beta[0]
    b = beta[1:1 + k].copy()
    B = np.zeros((k, k))
    for n_, (i, j) in enumerate(combinations(range(k), 2)):
        B[i, j] = B[j, i] = 0.5 * beta[1 + k + n_]
    for i in range(k):
        B[i, i] = beta[1 + k + k * (k - 1) // 2 + i]
    return b0, b, B


def fit_quadratic_table(table, factors: Sequence[Factor], response: str, **kw) -> QuadraticRSM:
    """:func:`fit_quadratic` from a DataFrame, an xarray Dataset (dim ``run``) or a mapping of columns."""
    X, y = table_to_arrays(table, factors, response)
    return fit_quadratic(X, y, factors, response=response, **kw)
