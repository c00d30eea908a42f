"""Posterior from several observed responses at once (e.g. repose angle AND bulk density), each with
its own surrogate and its own noise:

    log L(theta) = sum_q log N(y_q; mu_q(theta), obs_var_q + sur_var_q(theta) + sim_var_q)

The errors of the responses are taken as independent (one GP per response; the correlation of the
angle and the density residuals of one pile is not modelled).  Everything else (priors over the box,
emcee with independent ensembles, MAP, convergence verdict, InferenceData) is that of
:func:`inference.calibration.calibrate`, whose parts it reuses; the result is a
:class:`inference.calibration.Calibration`, so the comparison and plotting functions work on it.
The first response is the *primary* one (``likelihood.response``, ``predictive``).
"""
from __future__ import annotations

import json
from typing import Sequence

import numpy as np
import xarray as xr
from scipy import optimize

from inference.calibration.likelihood import GaussianLikelihood
from inference.calibration.posterior import Calibration, _Full, _to_inference_data, _versions
from inference.calibration.priors import make_prior
from inference.calibration.sampling import run_emcee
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
                "include_surrogate_variance": int(self.include_surrogate_variance),
                "surrogate": " + ".join(getattr(c.surrogate, "label", "?") for c in self.components)}


def calibrate_joint(surrogates, observed, obs_variances, *, simulation_variances=0.0, responses=None, units=None,
                    include_surrogate_variance: bool = True, priors=None, fixed: dict | None = None, seed: int = 0,
                    n_walkers: int | None = None, n_ensembles: int = 4, max_steps: int = 20000,
                    tau_factor: float = 50.0, check_every: int = 200, min_steps: int = 200,
                    n_predictive: int = 4000, **sampler_kwargs) -> Calibration:
    """Posterior of the parameters given several observed responses (see module docstring).

    ``surrogates``, ``observed``, ``obs_variances`` (variance of each observed value, e.g. sd^2 / n),
    ``simulation_variances`` (number or one per response), ``responses``, ``units``: one per response,
    the surrogates over the same parameters and box."""
    surs = [as_surrogate(s) for s in surrogates]
    m = len(surs)
    if not (len(observed) == len(obs_variances) == m):
        raise ValueError("need one observed value and one observation variance per surrogate")
    names_all = tuple(surs[0].names)
    for s in surs[1:]:
        if tuple(s.names) != names_all or not (np.allclose(s.lower, surs[0].lower) and np.allclose(s.upper, surs[0].upper)):
            raise ValueError("all surrogates must have the same parameters and design box")
    sim_v = np.broadcast_to(np.asarray(simulation_variances, float), (m,))
    responses = list(responses or [f"response_{i}" for i in range(m)])
    units = list(units or [""] * m)
    comps = [GaussianLikelihood(s, float(y), float(v), float(sv), include_surrogate_variance, r, u)
             for s, y, v, sv, r, u in zip(surs, observed, obs_variances, sim_v, responses, units)]
    lik = JointGaussianLikelihood(comps)
    fixed = dict(fixed or {})
    free = tuple(n for n in names_all if n not in fixed)
    idx = [names_all.index(n) for n in free]
    prior = make_prior(free, surs[0].lower[idx], surs[0].upper[idx], priors)
    full = _Full(names_all, free, fixed)

    def log_post(x):
        x = np.atleast_2d(x)
        lp = prior.logpdf(x)
        out = np.full(len(x), -np.inf)
        ok = np.isfinite(lp)
        if ok.any():
            out[ok] = lp[ok] + lik.loglike(full(x[ok]))
        return out

    run = run_emcee(log_post, prior.sample, free, n_walkers=n_walkers, n_ensembles=n_ensembles, seed=seed,
                    tau_factor=tau_factor, max_steps=max_steps, check_every=check_every, min_steps=min_steps,
                    **sampler_kwargs)
    flat, flat_lp = run.flat(), run.log_prob.reshape(-1)
    starts = flat[np.argsort(flat_lp)[-5:]]
    best_x, best_f = starts[-1], float(np.max(flat_lp))
    for x0 in starts:
        res = optimize.minimize(lambda z: -log_post(z[None])[0], x0, method="L-BFGS-B",
                                bounds=list(zip(prior.lower, prior.upper)))
        if np.isfinite(res.fun) and -res.fun > best_f:
            best_x, best_f = res.x, -float(res.fun)

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 1]))
    prior_draws = prior.sample(rng, n_predictive)
    post_ds = run.as_dataset()
    E, ND = post_ds.sizes["chain"], post_ds.sizes["draw"]
    common = {"created_by": "inference.virtual.joint.calibrate_joint", "seed": int(seed),
              "ensemble_seeds": json.dumps(run.ensemble_seeds), **_versions()}
    post_ds.attrs.update(common)
    post_ds.attrs.update({
        "converged": int(run.converged), "convergence_messages": "; ".join(run.messages) or "none",
        "tau_max": float(run.tau.max()), "rhat_max": float(np.nanmax(run.rhat)),
        "ess_bulk_min": float(np.nanmin(run.ess_bulk)), "acceptance_mean": float(np.mean(run.acceptance)),
        "thin": run.thin, "n_walkers": run.settings["n_walkers"], "chain_is": "independent emcee ensemble",
        "map": json.dumps({n: float(v) for n, v in zip(free, best_x)}), "prior": json.dumps(prior.describe()),
        "fixed": json.dumps(fixed), "likelihood": json.dumps(lik.describe()),
    })
    pp_vars, prp_vars, obs_vars = {}, {}, {}
    for c in comps:
        mu, sd = c.predictive(full(flat))
        mu_mean, _ = c.mean_variance(full(flat))
        pp_vars[c.response] = (("chain", "draw"), (mu + sd * rng.standard_normal(len(mu))).reshape(E, ND), {"units": c.units})
        pp_vars[f"{c.response}_mean"] = (("chain", "draw"), mu_mean.reshape(E, ND),
                                         {"units": c.units, "long_name": "surrogate mean response"})
        pmu, psd = c.predictive(full(prior_draws))
        prp_vars[c.response] = (("chain", "draw"), (pmu + psd * rng.standard_normal(len(pmu)))[None], {"units": c.units})
        obs_vars[c.response] = ((f"{c.response}_dim_0",), [c.observed],
                                {"units": c.units, "observation_variance": c.observation_variance})
    groups = {
        "posterior": post_ds,
        "sample_stats": xr.Dataset({"lp": (("chain", "draw"), run.log_prob.reshape(E, ND))},
                                   coords={"chain": post_ds.chain, "draw": post_ds.draw}, attrs=common),
        "posterior_predictive": xr.Dataset(pp_vars, coords={"chain": post_ds.chain, "draw": post_ds.draw}, attrs=common),
        "prior": xr.Dataset({n: (("chain", "draw"), prior_draws[None, :, j]) for j, n in enumerate(free)},
                            coords={"chain": [0], "draw": np.arange(n_predictive)}, attrs=common),
        "prior_predictive": xr.Dataset(prp_vars, coords={"chain": [0], "draw": np.arange(n_predictive)}, attrs=common),
        "observed_data": xr.Dataset(obs_vars, attrs=common),
    }
    return Calibration(free, lik, prior, run, fixed, np.asarray(best_x, float), best_f, _to_inference_data(groups),
                       int(seed), prior_draws)
