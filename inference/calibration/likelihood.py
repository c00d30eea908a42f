"""Gaussian likelihood of an observed response (e.g. the measured repose angle) given a surrogate.

    y_obs ~ N(mu(theta), observation_variance + surrogate_var(theta) + simulation_variance
                         [+ discrepancy_variance])

* ``observation_variance``: variance of the observed value, by default ``sd**2 / n`` of ``n`` repeated
  photos (the standard error of their mean squared); the user may set it directly.
* ``surrogate_var(theta)``: the surrogate's predictive variance of the mean response (switch off with
  ``include_surrogate_variance=False``).
* ``simulation_variance``: one simulated pile's run-to-run scatter (from replicates / centre points, the
  GP's white-noise term or the RSM's pure error), because the surrogate predicts the mean of many
  simulations while the measured pile is one realisation of the physical process; settable, 0 allowed.
* ``discrepancy_variance`` (default 0): a model-discrepancy term.  The observation is taken as
  ``y_obs = mu(theta) + delta + noise`` with a bias ``delta ~ N(0, s_delta^2)`` of the simulator against the
  measured system (one bias for the observed mean: it does not average out over repeated photos);
  ``delta`` is marginalised analytically, which adds ``s_delta^2`` to the variance of the observed mean.
  0 leaves every other number unchanged bit for bit.
All in response units (degrees for a repose angle).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .surrogates import Surrogate, predict_natural

__all__ = ["GaussianLikelihood", "observation_variance", "observation_from_dataset"]

_LOG2PI = np.log(2 * np.pi)


def observation_variance(sd: float, n: int = 1) -> float:
    """Variance of the mean of ``n`` repeated observations with per-observation sd ``sd``."""
    sd = float(sd)
    if not np.isfinite(sd) or sd < 0:
        raise ValueError(f"observation sd must be a finite number >= 0, got {sd}")
    if int(n) < 1:
        raise ValueError(f"number of repeated observations must be >= 1, got {n}")
    return sd**2 / int(n)


@dataclass
class GaussianLikelihood:
    surrogate: Surrogate
    observed: float
    observation_variance: float
    simulation_variance: float = 0.0
    include_surrogate_variance: bool = True
    response: str = "repose_angle"
    units: str = "degree"
    discrepancy_variance: float = 0.0

    def __post_init__(self):
        for nm in ("observed", "observation_variance", "simulation_variance", "discrepancy_variance"):
            v = float(getattr(self, nm))
            if not np.isfinite(v):
                raise ValueError(f"{nm} must be finite, got {v}")
            setattr(self, nm, v)
        if min(self.observation_variance, self.simulation_variance, self.discrepancy_variance) < 0:
            raise ValueError("variances must be >= 0")
        if self.observation_variance + self.simulation_variance <= 0 and not self.include_surrogate_variance:
            raise ValueError("total likelihood variance is zero: set an observation sd or a simulation scatter")

    def mean_variance(self, x):
        """Surrogate mean and total likelihood variance at natural-unit points ``(m, k)``."""
        mean, sd = predict_natural(self.surrogate, x)
        var = self.observation_variance + self.simulation_variance
        if self.discrepancy_variance:
            var = var + self.discrepancy_variance
        if self.include_surrogate_variance:
            var = var + sd**2
        return mean, np.maximum(np.broadcast_to(var, np.shape(mean)), 1e-300)

    def loglike(self, x):
        mean, var = self.mean_variance(x)
        return -0.5 * ((self.observed - mean) ** 2 / var + np.log(var) + _LOG2PI)

    def predictive(self, x):
        """Posterior-predictive mean and sd of a new observed value at ``x`` (all variance terms)."""
        mean, var = self.mean_variance(x)
        return mean, np.sqrt(var)

    def describe(self) -> dict:
        return {
            "response": self.response, "units": self.units, "observed": self.observed,
            "observation_variance": self.observation_variance,
            "simulation_variance": self.simulation_variance,
            "discrepancy_variance": self.discrepancy_variance,
            "include_surrogate_variance": int(self.include_surrogate_variance),
            "surrogate": getattr(self.surrogate, "label", type(self.surrogate).__name__),
        }


def observation_from_dataset(ds, assumed_sd: float | None = None, quantity: str = "repose_angle") -> dict:
    """``{observed, observation_sd, n_observations}`` for :func:`calibrate` from an observations Dataset
    (``inference.observations``: ``<quantity>_mean``, ``_sd``, ``_n``).  Where the dataset has no sd (the
    paper reports none) ``assumed_sd`` must be given; it is then an explicit assumption of the caller."""
    mean = float(ds[f"{quantity}_mean"])
    n = int(ds[f"{quantity}_n"]) if f"{quantity}_n" in ds else 1
    sd = float(ds[f"{quantity}_sd"]) if f"{quantity}_sd" in ds else float("nan")
    if not np.isfinite(sd):
        if assumed_sd is None:
            raise ValueError(f"the observations give no sd for {quantity}: pass assumed_sd (one observation's sd)")
        sd = float(assumed_sd)
    if not np.isfinite(mean):
        raise ValueError(f"{quantity}_mean is not a finite number")
    return {"observed": mean, "observation_sd": sd, "n_observations": max(n, 1)}
