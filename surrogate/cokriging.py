"""Two-fidelity co-kriging (the AR(1) model of Kennedy & O'Hagan 2000, fitted recursively as Le Gratiet &
Garnier 2014): a cheap response ``y_lo`` (a small pile) and the expensive one ``y_hi`` (the 2000-seed pile),

    y_lo(x) = f_lo(x) + e_lo,        y_hi(x) = rho * f_lo(x) + d(x) + e_hi,

``f_lo`` and the discrepancy ``d`` independent GPs (:func:`surrogate.gp.fit_gp`, the project's kernel), ``e`` each
fidelity's own scatter.  Recursive fit: ``f_lo`` on every cheap run; ``rho`` the level scale, the ratio of the expensive
runs' mean to ``f_lo``'s mean at their points (:func:`estimate_rho`); ``d`` on
``y_hi - rho * mean_lo(x_hi)``.  The prediction of the expensive mean response is
``rho * mean_lo + mean_d`` with variance ``rho^2 var_lo + var_d``; :meth:`CoKriging.level_variances` gives the
two parts, the basis of choosing which fidelity to run next.

Why not smt's MFK (the maintained library, tried first; ``python studies/coverage.py --stage mfk-check``,
``studies/results/coverage/mfk_check.md``): it fits the same recursive AR(1) model, and on the same emulated
nested designs (24 small + 8 large piles, 7 observables, 3 replicates) it was as good (median RMSE 1.04 against
our 1.09 pile-noise s.d.s, 90 % intervals covering 0.78 against 0.77) at 2.5x the CPU per fit (3.9 against
1.6 s); an SBC refits every observable's surrogate every iteration of every truth, and this module reuses the GP
of the single-fidelity fit at both levels, so the two methods differ only in their piles.
The design should be nested (an expensive run's point also has a cheap run), as MFK requires; it is not
enforced here, but ``rho`` is then estimated from ``f_lo``'s mean at the expensive points only.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .gp import HYPERPARAMETERS, GPRegression, fit_gp, with_hyperparameters

__all__ = ["CoKriging", "fit_cokriging", "RHO_RANGE"]

#: allowed range of the scale between the fidelities (a pile of a quarter of the seeds moves the same way)
RHO_RANGE = (0.2, 2.0)


@dataclass
class CoKriging:
    """A fitted two-fidelity surrogate of the expensive response (surrogate protocol of
    :mod:`inference.calibration.surrogates`: ``names``, ``lower``, ``upper``, ``mean_sd``)."""

    low: GPRegression
    discrepancy: GPRegression
    rho: float
    response: str = "response"
    units: str = ""
    input_units: str = "natural"  # mean_sd takes natural units (surrogate protocol)

    @property
    def label(self) -> str:
        return f"co-kriging of {self.response}"

    @property
    def names(self) -> tuple:
        return self.low.names

    @property
    def lower(self) -> np.ndarray:
        return self.low.lower

    @property
    def upper(self) -> np.ndarray:
        return self.low.upper

    @property
    def scatter_variance(self) -> float:
        """One expensive run's scatter (the discrepancy GP's white term)."""
        return float(self.discrepancy.noise_variance)

    @property
    def noise_variance(self) -> float:
        return self.scatter_variance

    @property
    def x_coded(self) -> np.ndarray:
        """Every point with a run at either fidelity (coded)."""
        return np.unique(np.vstack([self.low.x_coded, self.discrepancy.x_coded]), axis=0)

    def level_variances(self, x_natural) -> tuple[np.ndarray, np.ndarray]:
        """``(rho^2 var_lo, var_d)`` at natural points: the parts of the expensive mean's variance that cheap runs
        and expensive runs can remove."""
        _, s_lo = self.low.predict(x_natural)
        _, s_d = self.discrepancy.predict(x_natural)
        return self.rho**2 * s_lo**2, s_d**2

    def mean_sd(self, x_natural):
        """Mean and s.d. of the expensive mean response at natural points ``(m, k)``."""
        m_lo, s_lo = self.low.predict(x_natural)
        m_d, s_d = self.discrepancy.predict(x_natural)
        return self.rho * m_lo + m_d, np.sqrt(self.rho**2 * s_lo**2 + s_d**2)

    def predict(self, x_natural, include_noise: bool = False):
        mean, sd = self.mean_sd(x_natural)
        if include_noise:
            sd = np.sqrt(sd**2 + self.noise_variance)
        return mean, sd

    def predict_coded(self, x_coded, include_noise: bool = False):
        from .coding import decode

        return self.predict(decode(np.atleast_2d(x_coded), self.lower, self.upper), include_noise)

    def describe(self) -> dict:
        return {"kind": "AR(1) co-kriging (recursive)", "rho": float(self.rho),
                "low_runs": int(len(self.low.y)), "high_runs": int(len(self.discrepancy.y)),
                "low_noise_sd": float(np.sqrt(self.low.noise_variance)),
                "high_noise_sd": float(np.sqrt(self.discrepancy.noise_variance))}


def estimate_rho(mean_lo_at_hi: np.ndarray, y_hi: np.ndarray) -> float:
    """``rho``: the ratio of the expensive runs' mean to the cheap mean at their points (the level scale
    between the pile sizes: heights grow with the pile, angles hardly), clipped to :data:`RHO_RANGE`; what the
    scale misses the discrepancy GP takes (its trend).  A least-squares slope of ``y_hi`` on the cheap mean was
    tried first: with 8 noisy expensive runs it ranged 0.46-1.6 about a true 1.0 (toy of the tests)."""
    m, y = np.asarray(mean_lo_at_hi, float), np.asarray(y_hi, float)
    rho = float(np.mean(y) / np.mean(m)) if abs(np.mean(m)) > 1e-12 * max(1.0, float(np.abs(m).max())) else 1.0
    return float(np.clip(rho, *RHO_RANGE))


def fit_cokriging(x_lo, y_lo, x_hi, y_hi, lower, upper, names, *, kernel: str = "quad+matern52",
                  n_restarts: int = 2, seed: int = 0, response: str = "response", units: str = "",
                  length_scales: str = "fitted") -> CoKriging:
    """Fit :class:`CoKriging` (module docstring) to cheap runs ``(x_lo, y_lo)`` and expensive runs
    ``(x_hi, y_hi)``, natural units; each level needs at least ``k + 2`` runs.  ``length_scales``: how both GPs'
    hyper-parameters enter (:func:`surrogate.gp.with_hyperparameters`: "fitted", "integrated" (the length scales,
    as ``demcal fit``'s loop) or "sampled" (every hyper-parameter))."""
    x_lo, x_hi = np.atleast_2d(np.asarray(x_lo, float)), np.atleast_2d(np.asarray(x_hi, float))
    if length_scales not in HYPERPARAMETERS:  # before any fit
        raise ValueError(f"length_scales {length_scales!r} is not known: allowed {', '.join(HYPERPARAMETERS)}")

    def level(g):
        return with_hyperparameters(g, length_scales)

    low = level(fit_gp(x_lo, y_lo, lower, upper, names, kernel=kernel, n_restarts=n_restarts, seed=seed,
                       response=f"{response} (cheap)", units=units))
    m_lo = low.predict(x_hi)[0]
    rho = estimate_rho(m_lo, y_hi)
    d = level(fit_gp(x_hi, np.asarray(y_hi, float) - rho * m_lo, lower, upper, names, kernel=kernel,
                     n_restarts=n_restarts, seed=seed + 1, response=f"{response} discrepancy", units=units))
    return CoKriging(low, d, rho, response, units)
