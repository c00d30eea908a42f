"""Target optimisation on a fitted response surface, and the set of solutions.

Public API (stable; used by the Bayesian layer for comparison with the RSM optimum):

``desirability_target(y, target, low, high, s=1, t=1)``
    Derringer-Suich / Design-Expert desirability for the goal "response = target":
    ``((y-low)/(target-low))**s`` on ``[low, target]``, ``((high-y)/(high-target))**t`` on
    ``[target, high]``, 0 outside ``[low, high]``.  Vectorised.
``optimize_target(model, target, *, low=None, high=None, n_starts=50, n_iso=2000, seed=0)``
    -> :class:`TargetSolution`.  ``model`` is any object with ``factors`` (list of
    :class:`~surrogate.coding.Factor`) and ``predict_coded(coded (..., k)) -> (...)``; a
    ``gradient_coded`` method is used when present (e.g. :class:`~surrogate.rsm.QuadraticRSM`).
    The search is restricted to the design box, coded ``[-1, 1]^k``.  ``low``/``high`` are
    the desirability limits (Design-Expert default: the observed response range ``model.y``).

One measured response does not fix several parameters: every point of the iso-surface
``predict = target`` inside the box is an equally good (desirability 1) solution.  The result
therefore holds (a) the local solutions from ``n_starts`` seeded random starts, (b) the
*best* solution: the largest desirability, ties broken by the smallest standard error of
the predicted mean when the model provides one (otherwise the smallest distance from the
design centre), and (c) ``iso_points``: ``n_iso`` seeded random points of the box
projected onto the iso-surface (not area-uniform), and ``ranges``: each factor's
min/max on the iso-surface within the box (from the samples, refined by constrained
optimisation), with ``extreme_points`` attaining them.  Natural units are the factors' own units; coded
units are -1/+1 at the factors' low/high.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import optimize as spo

from .coding import to_natural

__all__ = ["desirability_target", "optimize_target", "TargetSolution"]


def desirability_target(y, target: float, low: float, high: float, s: float = 1.0, t: float = 1.0):
    """Design-Expert "target" desirability in [0, 1] (see module docstring)."""
    y = np.asarray(y, dtype=float)
    if not low < target < high:
        raise ValueError(f"desirability limits must satisfy low < target < high, got {low:g} < {target:g} < {high:g}")
    d = np.zeros_like(y)
    lo = (y >= low) & (y <= target)
    hi = (y > target) & (y <= high)
    d[lo] = ((y[lo] - low) / (target - low)) ** s
    d[hi] = ((high - y[hi]) / (high - target)) ** t
    return d


@dataclass
class TargetSolution:
    """Result of :func:`optimize_target` (natural units = factors' own units)."""

    target: float
    factor_names: list
    best_coded: np.ndarray
    best_natural: np.ndarray
    best_predicted: float
    best_desirability: float
    best_se: float
    solutions: pd.DataFrame  # one row per start: natural settings, coded_*, predicted, desirability, se
    iso_points: pd.DataFrame  # natural settings of sampled iso-surface points, with predicted
    ranges: dict  # name -> (min, max) on the iso-surface inside the box (natural)
    extreme_points: dict  # name -> {"min": natural point (k,), "max": natural point (k,)} attaining the range ends
    reachable: bool
    limits: tuple
    seed: int
    n_starts: int
    tol: float = field(default=1e-6)

    @property
    def best(self) -> dict:
        return dict(zip(self.factor_names, map(float, self.best_natural)))

    def summary(self) -> str:
        lines = [f"Target optimisation: response = {self.target:g} (desirability limits "
                 f"{self.limits[0]:g}..{self.limits[1]:g}; {self.n_starts} starts, seed {self.seed})"]
        if not self.reachable:
            lines.append("  target NOT reachable inside the design box; best = closest approach")
        lines.append("  best: " + ", ".join(f"{n}={v:.4g}" for n, v in self.best.items())
                     + f"  predicted {self.best_predicted:.4g}  desirability {self.best_desirability:.3f}")
        if self.ranges:
            lines.append(f"  solution set (iso-surface, {len(self.iso_points)} sampled points), range of each factor:")
            for n, (a, b) in self.ranges.items():
                lines.append(f"    {n}: {a:.4g} .. {b:.4g}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """JSON-ready: ``optimum`` {natural: {name: v}, coded, predicted, desirability} and
        ``solution_ranges`` {name: [min, max]} (the keys of ``demcal rsm --target --json``)."""
        from .jsonable import jsonable

        return jsonable({
            "target": self.target, "reachable": self.reachable, "seed": self.seed, "n_starts": self.n_starts,
            "desirability_limits": list(self.limits),
            "optimum": {"natural": self.best, "coded": dict(zip(self.factor_names, self.best_coded)),
                        "predicted": self.best_predicted, "desirability": self.best_desirability,
                        "se_mean": self.best_se},
            "solution_ranges": {n: [a, b] for n, (a, b) in self.ranges.items()},
            "solution_extremes": {n: {key: dict(zip(self.factor_names, v)) for key, v in e.items()}
                                  for n, e in self.extreme_points.items()},
            "n_solution_points": int(len(self.iso_points)),
        })

    def to_dataset(self):
        """The iso-surface sample as an xarray Dataset (dim ``point``), best solution in attrs."""
        import xarray as xr

        ds = xr.Dataset({n: ("point", self.iso_points[n].to_numpy()) for n in self.factor_names})
        ds["predicted"] = ("point", self.iso_points["predicted"].to_numpy())
        ds.attrs.update(target=self.target, seed=self.seed, n_starts=self.n_starts, reachable=int(self.reachable),
                        best_predicted=self.best_predicted, best_desirability=self.best_desirability,
                        description="points of the iso-surface predict == target inside the design box")
        for n, v in self.best.items():
            ds.attrs[f"best_{n}"] = v
        for n, (a, b) in self.ranges.items():
            ds[n].attrs.update(range_min=a, range_max=b)
        return ds


def _grad_fn(model, k):
    g = getattr(model, "gradient_coded", None)
    if g is not None:
        return g

    def num(x, h=1e-6):
        x = np.asarray(x, float)
        out = np.empty(x.shape)
        for i in range(k):
            e = np.zeros(k)
            e[i] = h
            out[..., i] = (model.predict_coded(x + e) - model.predict_coded(x - e)) / (2 * h)
        return out

    return num


def _project(model, grad, x, target, iters=60, tol=1e-9):
    """Newton projection of points ``(m, k)`` onto predict == target, clipped to the box."""
    x = np.clip(np.array(x, float), -1, 1)
    for _ in range(iters):
        r = model.predict_coded(x) - target
        if np.all(np.abs(r) < tol):
            break
        g = grad(x)
        g2 = np.sum(g * g, axis=-1)
        step = np.where(g2[:, None] > 0, (r / np.where(g2 > 0, g2, 1.0))[:, None] * g, 0.0)
        x = np.clip(x - step, -1, 1)
    return x, np.abs(model.predict_coded(x) - target)


def optimize_target(model, target: float, *, low: float | None = None, high: float | None = None,
                    n_starts: int = 50, n_iso: int = 2000, seed: int = 0, tol: float = 1e-6) -> TargetSolution:
    """Find settings in the design box whose predicted response equals ``target``; see module docstring.

    Steps: check the target and limits (:func:`_check_target`), maximise the desirability from ``n_starts``
    seeded starts and polish onto the surface (:func:`_local_solutions`), rank them (:func:`_solutions_table`),
    sample the iso-surface (:func:`_iso_surface`) and find each factor's extremes on it (:func:`_iso_extremes`).

    Parameters
    ----------
    model
        A fitted surface with ``factors`` and ``predict_coded`` (optionally ``gradient_coded``, ``y``, and
        ``predict_coded(..., return_se=True)``), e.g. :class:`~surrogate.rsm.QuadraticRSM`.
    target : float
        The response to hit.
    low, high : float, optional
        Desirability limits (default: the observed response range, ``model.y``).
    n_starts : int
        Seeded random starts of the optimiser.
    n_iso : int
        Random points projected onto the iso-surface.
    seed : int
        Seed of the starts and the iso-surface sample.
    tol : float
        Relative tolerance of "on the surface" (times ``max(1, |target|)``).

    Returns
    -------
    TargetSolution
        The best solution, every start's solution, the iso-surface sample, ranges and extremes on it.
    """
    factors = list(model.factors)
    k = len(factors)
    names = [f.name for f in factors]
    target, low, high = _check_target(model, target, low, high, n_starts)
    rng = np.random.default_rng(seed)
    grad = _grad_fn(model, k)
    sols, pred, se = _local_solutions(model, grad, target, rng.uniform(-1, 1, size=(n_starts, k)))
    des = desirability_target(pred, target, low, high)
    order = np.lexsort((se, -np.round(des, 6)))
    best = order[0]
    table = _solutions_table(sols, pred, des, se, order, factors)
    abs_tol = tol * max(1.0, abs(target))
    iso_x, iso = _iso_surface(model, grad, rng.uniform(-1, 1, size=(n_iso, k)), sols, pred, target, abs_tol,
                              factors)
    reachable = bool(len(iso_x))
    ranges, extremes = _iso_extremes(model, grad, iso_x, target, abs_tol, factors) if reachable else ({}, {})
    return TargetSolution(target=target, factor_names=names, best_coded=sols[best],
                          best_natural=to_natural(sols[best], factors), best_predicted=float(pred[best]),
                          best_desirability=float(des[best]), best_se=float(se[best]), solutions=table,
                          iso_points=iso, ranges=ranges, extreme_points=extremes, reachable=reachable,
                          limits=(low, high), seed=int(seed), n_starts=int(n_starts), tol=tol)


def _check_target(model, target, low, high, n_starts) -> tuple[float, float, float]:
    """The target and the desirability limits as floats; refused unless the target lies between the limits.

    Parameters
    ----------
    model, target, low, high, n_starts
        As :func:`optimize_target`.

    Returns
    -------
    tuple of float
        ``(target, low, high)``.
    """
    target = float(target)
    if not np.isfinite(target):
        raise ValueError(f"target must be a finite number, got {target!r}")
    yobs = np.asarray(getattr(model, "y", [target]), float)
    low = float(np.min(yobs)) if low is None else float(low)
    high = float(np.max(yobs)) if high is None else float(high)
    if not low < target < high:
        raise ValueError(f"target {target:g} must lie inside the desirability limits ({low:g}, {high:g}) "
                         "(default: the observed response range)")
    if n_starts < 1:
        raise ValueError(f"n_starts must be >= 1, got {n_starts}")
    return target, low, high


def _local_solutions(model, grad, target: float, starts: np.ndarray):
    """From each start, minimise (predicted - target)^2 in the coded box, then polish onto the surface.

    Parameters
    ----------
    model
        The fitted surface.
    grad : callable
        Its gradient in coded units (:func:`_grad_fn`).
    target : float
        The response to hit.
    starts : numpy.ndarray
        Coded starts (n, k).

    Returns
    -------
    tuple of numpy.ndarray
        ``(solutions (n, k) coded, their predictions, their standard errors of the mean)``; without
        ``return_se`` the "standard error" is the distance from the centre.
    """
    k = starts.shape[1]

    def obj(x):
        r = float(model.predict_coded(x)) - target
        return r * r, 2 * r * np.asarray(grad(x), float)

    sols = []
    for x0 in starts:
        r = spo.minimize(obj, x0, jac=True, method="L-BFGS-B", bounds=[(-1, 1)] * k,
                         options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 500})
        sols.append(np.clip(r.x, -1, 1))
    sols = np.array(sols)
    # polish onto the surface where possible
    sols_p, resid = _project(model, grad, sols, target)
    use = resid <= np.abs(model.predict_coded(sols) - target)
    sols = np.where(use[:, None], sols_p, sols)
    pred = model.predict_coded(sols)
    try:
        _, se = model.predict_coded(sols, return_se=True)
    except TypeError:
        se = np.linalg.norm(sols, axis=1)
    return sols, pred, se


def _solutions_table(sols, pred, des, se, order, factors: list) -> pd.DataFrame:
    """Every start's solution (natural and coded), prediction, desirability and SE, best first.

    Parameters
    ----------
    sols, pred, des, se : numpy.ndarray
        Coded solutions and their prediction, desirability and standard error.
    order : numpy.ndarray
        The ranking (desirability, then SE).
    factors : list of Factor
        The factors.

    Returns
    -------
    pandas.DataFrame
        One row per start.
    """
    names = [f.name for f in factors]
    table = pd.DataFrame(to_natural(sols, factors), columns=names)
    for i, n in enumerate(names):
        table[f"coded_{n}"] = sols[:, i]
    table["predicted"] = pred
    table["desirability"] = des
    table["se_mean"] = se
    return table.iloc[order].reset_index(drop=True)


def _iso_surface(model, grad, points, sols, pred, target: float, abs_tol: float, factors: list):
    """Random points projected onto predict == target (those that land on it), and the solutions on it.

    Parameters
    ----------
    model, grad
        The fitted surface and its gradient.
    points : numpy.ndarray
        Random coded points (n_iso, k).
    sols, pred : numpy.ndarray
        The optimiser's solutions and their predictions.
    target, abs_tol : float
        The response and the absolute tolerance of "on the surface".
    factors : list of Factor
        The factors.

    Returns
    -------
    tuple
        ``(coded points on the surface, DataFrame of them in natural units with ``predicted``)``.
    """
    k = len(factors)
    iso_x, iso_r = _project(model, grad, points, target)
    iso_x = np.vstack([iso_x[iso_r < abs_tol], sols[np.abs(pred - target) < abs_tol]])
    reachable = bool(len(iso_x))
    iso = pd.DataFrame(to_natural(iso_x, factors) if reachable else np.empty((0, k)),
                       columns=[f.name for f in factors])
    iso["predicted"] = model.predict_coded(iso_x) if reachable else np.empty(0)
    return iso_x, iso


def _iso_extremes(model, grad, iso_x: np.ndarray, target: float, abs_tol: float, factors: list):
    """Each factor's smallest and largest value on the iso-surface: the sample's, improved by SLSQP.

    Parameters
    ----------
    model, grad
        The fitted surface and its gradient.
    iso_x : numpy.ndarray
        Coded points on the surface (at least one).
    target, abs_tol : float
        The response and the absolute tolerance of "on the surface".
    factors : list of Factor
        The factors.

    Returns
    -------
    tuple of dict
        ``(ranges {name: (min, max)}, extremes {name: {"min": point, "max": point}})`` in natural units.
    """
    k = len(factors)
    names = [f.name for f in factors]
    f = lambda x: float(model.predict_coded(x))  # noqa: E731
    cons = {"type": "eq", "fun": lambda x: f(x) - target, "jac": lambda x: np.asarray(grad(x), float)}
    lo_c, hi_c = iso_x.min(0), iso_x.max(0)
    ext = {i: {"min": iso_x[np.argmin(iso_x[:, i])].copy(), "max": iso_x[np.argmax(iso_x[:, i])].copy()}
           for i in range(k)}
    for i in range(k):
        for sign, x0 in ((1.0, iso_x[np.argmin(iso_x[:, i])]), (-1.0, iso_x[np.argmax(iso_x[:, i])])):
            e = np.zeros(k)
            e[i] = sign
            r = spo.minimize(lambda x: sign * x[i], x0, jac=lambda x: e, constraints=[cons],
                             bounds=[(-1, 1)] * k, method="SLSQP", options={"ftol": 1e-12, "maxiter": 200})
            xr_ = np.clip(r.x, -1, 1)
            if abs(f(xr_) - target) < abs_tol:
                if sign > 0 and xr_[i] < lo_c[i]:
                    lo_c[i], ext[i]["min"] = xr_[i], xr_
                if sign < 0 and xr_[i] > hi_c[i]:
                    hi_c[i], ext[i]["max"] = xr_[i], xr_
    lo_n, hi_n = to_natural(lo_c, factors), to_natural(hi_c, factors)
    ranges = {n: (float(a), float(b)) for n, a, b in zip(names, lo_n, hi_n)}
    extremes = {names[i]: {key: to_natural(v, factors) for key, v in e.items()} for i, e in ext.items()}
    return ranges, extremes
