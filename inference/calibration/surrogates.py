"""The surrogate protocol the calibration uses, and adapters for the GP and the quadratic RSM.

A surrogate maps a parameter set to the predicted mean response and the standard deviation of that
prediction (the surrogate's own uncertainty about the mean response, not the run-to-run scatter):

    names: tuple of parameter names, in column order
    lower, upper: natural values at coded -1/+1 (the design box)
    input_units: "coded" or "natural": the units ``mean_sd`` expects
    mean_sd(x) -> (mean, sd), x of shape (m, k), both (m,)
    scatter_variance: estimate of one simulation run's scatter variance (response units^2) or None

The sampler always works in natural units; :func:`predict_natural` converts where needed.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from surrogate.coding import code

__all__ = ["Surrogate", "GPSurrogate", "RSMSurrogate", "LinearSurrogate", "as_surrogate", "predict_natural"]


@runtime_checkable
class Surrogate(Protocol):
    names: tuple
    lower: np.ndarray
    upper: np.ndarray
    input_units: str
    scatter_variance: float | None
    label: str

    def mean_sd(self, x) -> tuple[np.ndarray, np.ndarray]: ...


def predict_natural(surrogate: Surrogate, x_natural):
    """Mean and sd at natural-unit points ``(m, k)`` for any surrogate."""
    x = np.atleast_2d(np.asarray(x_natural, float))
    if surrogate.input_units == "coded":
        x = code(x, surrogate.lower, surrogate.upper)
    elif surrogate.input_units != "natural":
        raise ValueError(f"surrogate input_units must be 'coded' or 'natural', got {surrogate.input_units!r}")
    mean, sd = surrogate.mean_sd(x)
    return np.asarray(mean, float).reshape(-1), np.asarray(sd, float).reshape(-1)


class GPSurrogate:
    """Adapter for :class:`surrogate.gp.GPRegression` (coded units; sd of the mean response)."""

    input_units = "coded"

    def __init__(self, gp):
        self.gp = gp
        self.names = tuple(gp.names)
        self.lower = np.asarray(gp.lower, float)
        self.upper = np.asarray(gp.upper, float)
        self.scatter_variance = float(gp.noise_variance)
        self.label = f"Gaussian process ({gp.kernel} + white noise)"

    def mean_sd(self, x):
        return self.gp.predict_coded(x)


class RSMSurrogate:
    """Adapter for :class:`surrogate.rsm.QuadraticRSM` (coded units; sd = standard error of the fitted mean).

    ``scatter_variance`` is the pure-error mean square (replicated runs) when the design has
    replicates, else the residual mean square."""

    input_units = "coded"

    def __init__(self, rsm):
        self.rsm = rsm
        self.names = tuple(f.name for f in rsm.factors)
        self.lower = np.array([f.low for f in rsm.factors], float)
        self.upper = np.array([f.high for f in rsm.factors], float)
        ms = rsm.pure_error.get("ms", np.nan) if isinstance(rsm.pure_error, dict) else np.nan
        if not np.isfinite(ms):
            ms = float(rsm.std_dev) ** 2
        self.scatter_variance = float(ms)
        self.label = "quadratic response surface (OLS)"

    def mean_sd(self, x):
        m, se = self.rsm.predict_coded(np.asarray(x, float), return_se=True)
        return np.asarray(m, float), np.asarray(se, float)


@dataclass
class LinearSurrogate:
    """``mean = intercept + slope @ x`` in natural units with a constant sd (for tests and toy problems)."""

    names: tuple
    lower: np.ndarray
    upper: np.ndarray
    intercept: float
    slope: np.ndarray
    sd: float = 0.0
    scatter_variance: float | None = None
    input_units: str = "natural"
    label: str = "linear surrogate"

    def __post_init__(self):
        self.names = tuple(self.names)
        self.lower = np.asarray(self.lower, float)
        self.upper = np.asarray(self.upper, float)
        self.slope = np.asarray(self.slope, float)

    def mean_sd(self, x):
        x = np.atleast_2d(np.asarray(x, float))
        m = self.intercept + x @ self.slope
        return m, np.full(len(m), float(self.sd))


def as_surrogate(obj) -> Surrogate:
    """Wrap a fitted GP or quadratic RSM (or pass through anything that already is a surrogate)."""
    if isinstance(obj, (GPSurrogate, RSMSurrogate, LinearSurrogate)):
        return obj
    if hasattr(obj, "gpr") and hasattr(obj, "predict_coded"):
        return GPSurrogate(obj)
    if hasattr(obj, "factors") and hasattr(obj, "predict_coded") and hasattr(obj, "pure_error"):
        return RSMSurrogate(obj)
    if all(hasattr(obj, a) for a in ("names", "lower", "upper", "input_units", "mean_sd")):
        return obj
    raise TypeError(f"cannot use {type(obj).__name__} as a surrogate: it needs names, lower, upper, "
                    "input_units and mean_sd(x) -> (mean, sd)")
