"""Posterior from several observed responses at once (e.g. repose angle AND bulk density), each with
its own surrogate and its own noise:

    log L(theta) = sum_q log N(y_q; mu_q(theta), obs_var_q + sur_var_q(theta) + sim_var_q [+ s_delta_q^2])

The errors of the responses are taken as independent (one GP per response; the correlation of the
angle and the density residuals of one pile is not modelled).  Everything else (priors over the box,
emcee with independent ensembles, MAP, convergence verdict, InferenceData) is that of
:func:`inference.calibration.calibrate` (both are :func:`inference.calibration.calibrate_likelihood`); the result is a
:class:`inference.calibration.Calibration`, so the comparison and plotting functions work on it.
``s_delta_q`` (``discrepancy_sds``, default 0): a model-discrepancy bias ``delta_q ~ N(0, s_delta_q^2)``
per observed response, independent across responses, marginalised analytically
(:class:`inference.calibration.likelihood.GaussianLikelihood`).
The first response is the *primary* one (``likelihood.response``, ``predictive``).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from inference.calibration.likelihood import GaussianLikelihood
from inference.calibration.posterior import Calibration, calibrate_likelihood
from inference.calibration.surrogates import as_surrogate

__all__ = ["JointGaussianLikelihood", "calibrate_joint"]


class JointGaussianLikelihood:
    """Sum of independent :class:`GaussianLikelihood` terms; attributes of the first (primary) term are
    exposed under the single-response names (``observed``, ``response``, ``units``, ...)."""

    def __init__(self, components: Sequence[GaussianLikelihood]):
        self.components = list(components)
        if not self.components:
            raise ValueError("a joint likelihood needs at least one response")
        p = self.components[0]
        self.surrogate, self.observed, self.response, self.units = p.surrogate, p.observed, p.response, p.units
        self.observation_variance, self.simulation_variance = p.observation_variance, p.simulation_variance
        self.discrepancy_variance = p.discrepancy_variance
        self.include_surrogate_variance = p.include_surrogate_variance
        self.responses = [c.response for c in self.components]

    def loglike(self, x):
        return np.sum([c.loglike(x) for c in self.components], axis=0)

    def mean_variance(self, x):
        return self.components[0].mean_variance(x)

    def predictive(self, x):
        return self.components[0].predictive(x)

    def predictive_all(self, x) -> dict:
        return {c.response: c.predictive(x) for c in self.components}

    def describe(self) -> dict:
        return {"joint_of": self.responses, "components": [c.describe() for c in self.components],
                "response": self.response, "units": self.units, "observed": self.observed,
                "observation_variance": self.observation_variance, "simulation_variance": self.simulation_variance,
                "discrepancy_variance": self.discrepancy_variance,
                "include_surrogate_variance": int(self.include_surrogate_variance),
                "surrogate": " + ".join(getattr(c.surrogate, "label", "?") for c in self.components)}


def calibrate_joint(surrogates, observed, obs_variances, *, simulation_variances=0.0, responses=None, units=None,
                    include_surrogate_variance: bool = True, priors=None, fixed: dict | None = None, seed: int = 0,
                    discrepancy_sds=0.0, **sampler_kwargs) -> Calibration:
    """Posterior of the parameters given several observed responses (see module docstring).

    ``surrogates``, ``observed``, ``obs_variances`` (variance of each observed value, e.g. sd^2 / n),
    ``simulation_variances`` (number or one per response), ``responses``, ``units``: one per response,
    the surrogates over the same parameters and box.  ``discrepancy_sds`` (number or one per response): s.d.
    of each response's model-discrepancy bias (0: none, the same posterior bit for bit).  Sampling, MAP and
    InferenceData: :func:`inference.calibration.calibrate_likelihood` (``sampler_kwargs`` go there)."""
    surs = [as_surrogate(s) for s in surrogates]
    m = len(surs)
    if not (len(observed) == len(obs_variances) == m):
        raise ValueError("need one observed value and one observation variance per surrogate")
    for s in surs[1:]:
        if tuple(s.names) != tuple(surs[0].names) or not (np.allclose(s.lower, surs[0].lower)
                                                          and np.allclose(s.upper, surs[0].upper)):
            raise ValueError("all surrogates must have the same parameters and design box")
    sim_v = np.broadcast_to(np.asarray(simulation_variances, float), (m,))
    disc_sd = np.broadcast_to(np.asarray(discrepancy_sds, float), (m,))
    if not (np.isfinite(disc_sd).all() and (disc_sd >= 0).all()):
        raise ValueError(f"discrepancy sds must be finite numbers >= 0, got {disc_sd.tolist()}")
    responses = list(responses or [f"response_{i}" for i in range(m)])
    units = list(units or [""] * m)
    comps = [GaussianLikelihood(s, float(y), float(v), float(sv), include_surrogate_variance, r, u, float(d) ** 2)
             for s, y, v, sv, r, u, d in zip(surs, observed, obs_variances, sim_v, responses, units, disc_sd)]
    return calibrate_likelihood(JointGaussianLikelihood(comps), priors=priors, fixed=fixed, seed=seed,
                                created_by="inference.virtual.joint.calibrate_joint", **sampler_kwargs)
