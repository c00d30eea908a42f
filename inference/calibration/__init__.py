"""Bayesian calibration: a surrogate (GP or quadratic RSM), a Gaussian likelihood of the observed
response, priors over the design box, emcee sampling, and the comparison with the RSM optimum.

The calibration on the paper's own data (the ``demcal reproduce`` section) is :mod:`inference.paper.bayes`."""
from .compare import Comparison, compare_with_optimum
from .likelihood import GaussianLikelihood, observation_from_dataset, observation_variance
from .posterior import Calibration, calibrate, calibrate_likelihood, hdi
from .priors import Prior, TruncatedNormal, Uniform, make_prior, parse_prior_spec
from .sampling import EmceeRun, run_emcee
from .surrogates import GPSurrogate, LinearSurrogate, RSMSurrogate, Surrogate, as_surrogate, predict_natural

__all__ = [
    "GaussianLikelihood", "observation_from_dataset", "observation_variance",
    "Calibration", "calibrate", "calibrate_likelihood", "hdi",
    "Prior", "TruncatedNormal", "Uniform", "make_prior", "parse_prior_spec", "EmceeRun", "run_emcee",
    "GPSurrogate", "LinearSurrogate", "RSMSurrogate", "Surrogate", "as_surrogate", "predict_natural",
    "Comparison", "compare_with_optimum",
]
