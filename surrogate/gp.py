"""Gaussian-process regression of a response over design runs, in coded units.

Conventions
-----------
* Inputs are **coded** factor values, ``x_coded = (x - centre) / half_range`` with the natural
  ``low``/``high`` levels at coded -1/+1 (the design box).  ``predict`` takes natural units and codes
  them; ``predict_coded`` takes coded units.
* Kernel: ``C * Matern(nu=2.5, anisotropic length scales in coded units) + White`` (or Matern 3/2,
  RBF); the default ``"quad+matern52"`` adds a Bayesian quadratic trend ``C * DotProduct(sigma_0)^2``,
  so the GP reverts to a quadratic, not to a constant, away from the runs; the white term is the
  simulation's own run-to-run scatter, so replicated runs (centre points) are allowed and inform it.
  ``y`` is normalised (zero mean, unit variance) before fitting (scikit-learn ``normalize_y=True``);
  everything reported is back in response units.
* ``predict_coded`` returns the predictive mean and standard deviation of the **mean response**
  (the latent function, white noise excluded) unless ``include_noise=True``.

Leave-one-out cross-validation (:func:`loo_cv`) refits the hyper-parameters on every left-out set,
so it is honest; :func:`quadratic_press` gives the quadratic response surface's leave-one-out
(PRESS) residuals, ``e_i / (1 - h_ii)``, for comparison (:func:`compare_loo`).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from itertools import combinations

import numpy as np
import xarray as xr
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, DotProduct, Matern, WhiteKernel

from . import kernels
from .coding import code, decode  # natural <-> coded over the box; re-exported as surrogate.gp.code/decode

__all__ = [
    "GPRegression",
    "fit_gp",
    "integrate_length_scales",
    "sample_hyperparameters",
    "with_hyperparameters",
    "HYPERPARAMETERS",
    "loo_cv",
    "quadratic_press",
    "compare_loo",
    "code",
    "decode",
]

#: the kernels :func:`fit_gp` knows (``quad+``: with a Bayesian quadratic trend)
KERNELS = ("quad+matern52", "quad+matern32", "matern52", "matern32", "rbf")


def _check_box(names, lower, upper):
    lower = np.atleast_1d(np.asarray(lower, float))
    upper = np.atleast_1d(np.asarray(upper, float))
    if lower.shape != upper.shape or lower.shape != (len(names),):
        raise ValueError(f"lower/upper must have one value per factor ({len(names)}): got {lower}, {upper}")
    for n, lo, hi in zip(names, lower, upper):
        if not (np.isfinite(lo) and np.isfinite(hi)) or lo >= hi:
            raise ValueError(f"factor {n!r}: low {lo} must be finite and below high {hi}")
    return lower, upper


def _make_kernel(kind: str, k: int):
    """``C * stationary + White``; ``quad+...`` adds a Bayesian quadratic trend ``C * DotProduct^2``
    (a GP whose mean may be any quadratic polynomial, with its coefficient uncertainty)."""
    if kind not in KERNELS:
        raise ValueError(f"kernel {kind!r} not known; allowed: {', '.join(KERNELS)}")
    ls = np.ones(k)
    # coded units: a three-level design cannot resolve length scales much below its level spacing
    bounds = (0.5, 100.0)
    stationary = kind.split("+")[-1]
    if stationary == "rbf":
        base = RBF(length_scale=ls, length_scale_bounds=bounds)
    else:
        base = Matern(length_scale=ls, length_scale_bounds=bounds, nu=2.5 if stationary == "matern52" else 1.5)
    kern = ConstantKernel(1.0, (1e-3, 1e3)) * base
    if kind.startswith("quad+"):
        kern = ConstantKernel(1.0, (1e-3, 1e3)) * DotProduct(1.0, (1e-2, 1e2)) ** 2 + kern
    return kern + WhiteKernel(1e-2, (1e-8, 1.0))


@dataclass
class GPRegression:
    """A fitted GP surrogate (results object).  Build with :func:`fit_gp`."""

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    x_coded: np.ndarray
    y: np.ndarray
    kernel: str
    seed: int
    n_restarts: int
    response: str = "response"
    units: str = ""
    gpr: GaussianProcessRegressor = field(repr=False, default=None)
    _linv: np.ndarray = field(repr=False, default=None)
    #: ``[(weight, GaussianProcessRegressor)]`` when the length scales are integrated over
    #: (:func:`integrate_length_scales`); empty: the fitted ones are taken as known
    mixture: list = field(repr=False, default_factory=list)
    mixture_factors: tuple = ()

    def __getstate__(self):  # the prediction caches (closures) are rebuilt on first use, not pickled
        state = dict(self.__dict__)
        for k in ("_linv", "_cross", "_diag", "_scale", "_shift", "_parts"):
            state.pop(k, None)
        state["_linv"] = None
        return state

    # -- prediction ---------------------------------------------------------------------------
    coded_units = True  # predict_coded is the native call (surrogate protocol)

    def predict_coded(self, x_coded, include_noise: bool = False):
        """Mean and sd of the response at coded points ``(m, k)``; sd of the mean response unless
        ``include_noise`` (then one new simulation run's scatter is added)."""
        xc = np.atleast_2d(np.asarray(x_coded, float))
        if xc.shape[-1] != len(self.names):
            raise ValueError(f"expected {len(self.names)} factors per point, got shape {xc.shape}")
        if self._linv is None:  # cache L^-1: a small matmul is far cheaper than a triangular solve per call
            self._parts = _Predictor(self.gpr, self.mixture, self.mixture_factors)
            self._linv = self._parts.linv
        w, means, vars_, noise = self._parts(xc)
        mean = w @ means  # the mixture's moments (one part: the GP itself)
        var = w @ (vars_ - noise[:, None] + (means - mean) ** 2)  # of the mean response
        if include_noise:
            var = var + w @ noise
        return mean, np.sqrt(np.clip(var, 0.0, None))

    def predict(self, x_natural, include_noise: bool = False):
        """Mean and sd at natural-unit points ``(m, k)`` (coded internally)."""
        return self.predict_coded(code(x_natural, self.lower, self.upper), include_noise=include_noise)

    # -- fitted hyper-parameters -------------------------------------------------------------
    @property
    def _y_scale(self) -> float:
        return float(np.atleast_1d(self.gpr._y_train_std)[0])

    @property
    def noise_variance(self) -> float:
        """Fitted white-noise variance in response units squared (the simulation scatter)."""
        return float(self.gpr.kernel_.k2.noise_level) * self._y_scale**2

    @property
    def _stationary(self):
        k1 = self.gpr.kernel_.k1
        return k1.k2 if self.kernel.startswith("quad+") else k1

    @property
    def signal_sd(self) -> float:
        """Sd of the stationary (Matern/RBF) component, response units."""
        return float(np.sqrt(self._stationary.k1.constant_value)) * self._y_scale

    @property
    def length_scales(self) -> np.ndarray:
        """Anisotropic length scales in coded units, one per factor."""
        return np.atleast_1d(self._stationary.k2.length_scale).astype(float)

    @property
    def log_marginal_likelihood(self) -> float:
        return float(self.gpr.log_marginal_likelihood_value_)

    def hyperparameters(self) -> xr.Dataset:
        return xr.Dataset(
            {
                "length_scale": ("factor", self.length_scales, {"units": "coded"}),
                "signal_sd": ((), self.signal_sd, {"units": self.units}),
                "noise_sd": ((), np.sqrt(self.noise_variance), {"units": self.units}),
                "log_marginal_likelihood": ((), self.log_marginal_likelihood),
            },
            coords={"factor": list(self.names)},
            attrs={"kernel": str(self.gpr.kernel_), "seed": self.seed, "n_restarts": self.n_restarts},
        )

    def summary(self) -> str:
        ls = ", ".join(f"{n} {v:.3g}" for n, v in zip(self.names, self.length_scales))
        return (
            f"GP ({self.kernel} + white), {len(self.y)} runs, {len(self.names)} factors (coded units)\n"
            f"  length scales (coded): {ls}\n"
            f"  signal sd {self.signal_sd:.4g} {self.units}, noise sd {np.sqrt(self.noise_variance):.4g} {self.units}\n"
            f"  log marginal likelihood {self.log_marginal_likelihood:.4g}; kernel {self.gpr.kernel_}"
        )

    def loo(self) -> xr.Dataset:
        """Honest leave-one-out cross-validation (hyper-parameters refitted each time)."""
        return loo_cv(self)


class _Predictor:
    """``(weights (P,), means (P, m), variances (P, m), noise variances (P,))`` of the P parts of a GP at coded
    points (P = 1: the fitted GP; else its mixture), without scikit-learn's per-call overhead: ``k(x, X_train)``
    and its diagonal compiled (:mod:`surrogate.kernels`), each ``L^-1`` cached; variances include each part's
    noise.  A length-scale mixture (``factors``) and a mixture over every hyper-parameter
    (:func:`sample_hyperparameters`) are each evaluated in one call.  The parts share the training runs and y's
    normalisation."""

    def __init__(self, g: GaussianProcessRegressor, mixture=(), factors=()):
        parts = list(mixture) or [(1.0, g)]
        self.w = np.array([float(w) for w, _ in parts])
        self.linvs = np.stack([np.linalg.inv(r.L_) for _, r in parts])
        self.alphas = np.stack([np.ravel(r.alpha_) for _, r in parts])
        self.linv = self.linvs[0]
        self.scale = float(np.atleast_1d(g._y_train_std)[0])
        self.shift = float(np.atleast_1d(g._y_train_mean)[0])
        self.noise = np.array([float(r.kernel_.k2.noise_level) for _, r in parts]) * self.scale**2
        if mixture and not factors:  # every part its own hyper-parameters
            self.cross = kernels.compile_cross_parts([r.kernel_ for _, r in parts], g.X_train_)
            self.diag = kernels.compile_diag_parts([r.kernel_ for _, r in parts])
        else:
            self.cross = kernels.compile_cross(g.kernel_, g.X_train_, factors if mixture else None)
            diag = kernels.compile_diag(g.kernel_)  # the same for every part (a stationary kernel's is its scale)
            self.diag = lambda X: diag(X)[None]

    def __call__(self, xc):
        kt = self.cross(xc)
        kt = kt[None] if kt.ndim == 2 else kt  # (P, m, n)
        means = (kt @ self.alphas[:, :, None])[..., 0] * self.scale + self.shift
        v = self.linvs @ kt.transpose(0, 2, 1)  # (P, n, m), batched BLAS
        return self.w, means, (self.diag(xc) - (v * v).sum(1)) * self.scale**2, self.noise


#: the grid of :func:`integrate_length_scales`: every fitted length scale times each factor (log-spaced)
LENGTH_SCALE_FACTORS = (0.25, 0.35, 0.5, 0.71, 1.0, 1.41)
#: parts of the mixture below this share of the weight are dropped (the rest renormalised)
MIN_PART_WEIGHT = 1e-3


def integrate_length_scales(gp: "GPRegression", factors=LENGTH_SCALE_FACTORS) -> "GPRegression":
    """The GP with its length scales integrated over instead of taken as known: its stationary kernel's length
    scales times each of ``factors`` (the other hyper-parameters as fitted), each part weighted by its marginal
    likelihood (a log-uniform prior over the common factor); predictions are the mixture's mean and variance.

    Why (issue #38, ``studies/coverage_diagnosis.py``): at the SBC truths the plug-in GP's error of the mean
    response ran ~1.5x its stated s.d. (squared distance 16.9 where chi^2_7 gives 7, 40 truths), its fitted
    length scale carrying less than half the marginal likelihood of a grid around it."""
    g = gp.gpr
    parts, lml = [], []
    for f in factors:
        kern = g.kernel_.clone_with_theta(kernels._scaled_theta(g.kernel_, f))
        r = GaussianProcessRegressor(kernel=kern, optimizer=None, normalize_y=True).fit(g.X_train_, gp.y)
        parts.append(r)
        lml.append(float(r.log_marginal_likelihood_value_))
    w = np.exp(np.array(lml) - max(lml))
    keep = w >= MIN_PART_WEIGHT * w.sum()  # parts that cannot move a prediction cost time only
    parts, w, factors = [r for r, k in zip(parts, keep) if k], w[keep], tuple(np.asarray(factors, float)[keep])
    return _with_mixture(gp, list(zip((w / w.sum()).tolist(), parts)), tuple(float(f) for f in factors))


def _with_mixture(gp: "GPRegression", parts: list, factors: tuple = ()) -> "GPRegression":
    """A copy of ``gp`` (the fitted GP kept as ``gpr``) predicting from the mixture ``parts`` (``[(w, GPR)]``;
    ``factors``: the length-scale factors when the parts differ only in those)."""
    gp2 = GPRegression(gp.names, gp.lower, gp.upper, gp.x_coded, gp.y, gp.kernel, gp.seed, gp.n_restarts,
                       gp.response, gp.units, gp.gpr)
    gp2.mixture, gp2.mixture_factors = parts, factors
    return gp2


def sample_hyperparameters(gp: "GPRegression", n_parts: int = 16, steps: int = 400,
                           seed: int | None = None) -> "GPRegression":
    """The GP with every kernel hyper-parameter (length scales, amplitudes, noise) integrated over instead of
    taken as fitted: an affine-invariant ensemble (emcee, 2k + 2 walkers started around the fitted values) samples
    the log hyper-parameters under the marginal likelihood, flat within the kernel's bounds; ``n_parts`` draws from
    the chain's second half make an equal-weight mixture, whose mean and variance are the predictions.
    Seeded (``seed``; default the GP's own).

    Why (issue #38, ``studies/gp_error_at_truth.py``): at 40 SBC truths, on the fits' own designs, the GP's error
    of the mean response ran at a squared distance of 16.7 over 7 observables with the fitted hyper-parameters,
    13.8 with the length scales integrated (:func:`integrate_length_scales`) and less with every hyper-parameter
    sampled (chi^2_7 gives 7): the fitted amplitudes and noise are uncertain too on ~60 noisy piles."""
    import emcee

    g = gp.gpr
    theta, bounds = g.kernel_.theta, g.kernel_.bounds
    lo, hi = bounds[:, 0], bounds[:, 1]

    def log_prob(t):
        if np.any(t < lo) or np.any(t > hi):
            return -np.inf
        return float(g.log_marginal_likelihood(t))

    rng = np.random.default_rng(gp.seed if seed is None else seed)
    k = len(theta)
    walkers = 2 * k + 2
    start = np.clip(theta + 0.05 * rng.standard_normal((walkers, k)), lo + 1e-6, hi - 1e-6)
    ens = emcee.EnsembleSampler(walkers, k, log_prob)
    ens.random_state = np.random.RandomState(int(rng.integers(2**31))).get_state()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # near-singular kernels at the bounds: their likelihood says so
        ens.run_mcmc(start, int(steps), progress=False)
    chain = ens.get_chain(discard=int(steps) // 2, flat=True)
    parts = []
    for t in chain[rng.choice(len(chain), int(n_parts), replace=False)]:
        r = GaussianProcessRegressor(kernel=g.kernel_.clone_with_theta(t), optimizer=None, normalize_y=True)
        parts.append((1.0 / n_parts, r.fit(g.X_train_, gp.y)))
    return _with_mixture(gp, parts)


#: how a GP's hyper-parameters enter its predictions (:func:`with_hyperparameters`)
HYPERPARAMETERS = ("integrated", "sampled", "fitted")


def with_hyperparameters(gp: "GPRegression", how: str, seed: int | None = None) -> "GPRegression":
    """``gp`` with its hyper-parameters ``how``: "fitted" (taken as known: ``gp`` itself), "integrated" (the
    length scales over a grid, :func:`integrate_length_scales`) or "sampled" (all of them,
    :func:`sample_hyperparameters`)."""
    if how not in HYPERPARAMETERS:
        raise ValueError(f"GP hyper-parameters {how!r} is not known: allowed {', '.join(HYPERPARAMETERS)}")
    if how == "integrated":
        return integrate_length_scales(gp)
    return sample_hyperparameters(gp, seed=seed) if how == "sampled" else gp


def _fit_sklearn(xc, y, kernel, n_restarts, seed):
    gpr = GaussianProcessRegressor(
        kernel=_make_kernel(kernel, xc.shape[1]),
        normalize_y=True,
        n_restarts_optimizer=n_restarts,
        random_state=np.random.RandomState(seed),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gpr.fit(xc, y)
    return gpr


def fit_gp(
    x,
    y,
    lower,
    upper,
    names=None,
    *,
    coded: bool = False,
    kernel: str = "quad+matern52",
    n_restarts: int = 3,
    seed: int = 0,
    response: str = "response",
    units: str = "",
) -> GPRegression:
    """Fit a GP to design runs.

    ``x``: ``(n, k)`` factor settings, natural units (or coded if ``coded=True``); ``y``: ``(n,)``
    responses (replicated settings allowed); ``lower``/``upper``: natural values at coded -1/+1.
    Hyper-parameters by maximum marginal likelihood with ``n_restarts`` random restarts (seeded).
    """
    x = np.atleast_2d(np.asarray(x, float))
    y = np.asarray(y, float).ravel()
    if names is None:
        names = tuple(f"x{i + 1}" for i in range(x.shape[1]))
    names = tuple(names)
    lower, upper = _check_box(names, lower, upper)
    if x.shape != (len(y), len(names)):
        raise ValueError(f"x must be (n runs, {len(names)} factors) matching y ({len(y)} runs); got {x.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("x and y must be finite (no missing values)")
    if len(y) < len(names) + 2:
        raise ValueError(f"too few runs ({len(y)}) for a GP over {len(names)} factors; need at least {len(names) + 2}")
    if n_restarts < 0:
        raise ValueError(f"n_restarts must be >= 0, got {n_restarts}")
    xc = x if coded else code(x, lower, upper)
    gpr = _fit_sklearn(xc, y, kernel, n_restarts, seed)
    return GPRegression(names, lower, upper, xc, y, kernel, int(seed), int(n_restarts), response, units, gpr)


def loo_cv(gp: GPRegression, n_restarts: int | None = None) -> xr.Dataset:
    """Leave-one-out CV of a GP: for each run, refit (hyper-parameters included, from the kernel's
    default start plus ``n_restarts`` random restarts; default: as the fit) on the others and predict it.
    Returns per-run prediction, sd (mean response + noise), residual, standardised residual, and ``rmse`` /
    ``coverage95`` in attrs and variables."""
    n = len(gp.y)
    nr = gp.n_restarts if n_restarts is None else int(n_restarts)
    pred = np.empty(n)
    sd = np.empty(n)
    for i in range(n):
        keep = np.arange(n) != i
        sub = _fit_sklearn(gp.x_coded[keep], gp.y[keep], gp.kernel, nr, gp.seed + 1 + i)
        m, s = sub.predict(gp.x_coded[i : i + 1], return_std=True)  # includes the noise term
        pred[i], sd[i] = m[0], s[0]
    resid = gp.y - pred
    z = resid / sd
    rmse = float(np.sqrt(np.mean(resid**2)))
    ds = xr.Dataset(
        {
            "observed": ("run", gp.y, {"units": gp.units}),
            "predicted": ("run", pred, {"units": gp.units}),
            "predictive_sd": ("run", sd, {"units": gp.units, "note": "sd of a new run (noise included)"}),
            "residual": ("run", resid, {"units": gp.units}),
            "standardised_residual": ("run", z),
            "rmse": ((), rmse, {"units": gp.units}),
            "coverage95": ((), float(np.mean(np.abs(z) < 1.959964))),
        },
        coords={"run": np.arange(1, n + 1)},
        attrs={"method": "leave-one-out, hyper-parameters refitted per left-out run",
               "kernel": gp.kernel, "seed": gp.seed, "n_restarts": nr},
    )
    return ds


def quadratic_terms(x_coded) -> tuple[np.ndarray, list[str]]:
    """Full quadratic model matrix in coded units: 1, A, B, ..., A:B, ..., A^2, ...
    (term names with letters A, B, C, ... as in the RSM tables)."""
    xc = np.atleast_2d(np.asarray(x_coded, float))
    k = xc.shape[1]
    letters = [chr(ord("A") + i) for i in range(k)]
    cols, names = [np.ones(len(xc))], ["Intercept"]
    for i in range(k):
        cols.append(xc[:, i])
        names.append(letters[i])
    for i, j in combinations(range(k), 2):
        cols.append(xc[:, i] * xc[:, j])
        names.append(f"{letters[i]}:{letters[j]}")
    for i in range(k):
        cols.append(xc[:, i] ** 2)
        names.append(f"{letters[i]}^2")
    return np.column_stack(cols), names


def quadratic_press(x_coded, y) -> xr.Dataset:
    """Leave-one-out (PRESS) residuals of the full quadratic least-squares fit:
    ``e_i / (1 - h_ii)`` with ``h`` the hat matrix (exactly the residual of a refit without run i)."""
    X, _ = quadratic_terms(x_coded)
    y = np.asarray(y, float).ravel()
    if X.shape[0] <= X.shape[1]:
        raise ValueError(f"too few runs ({X.shape[0]}) for a quadratic in {np.atleast_2d(x_coded).shape[1]} factors")
    q, r = np.linalg.qr(X)
    if np.min(np.abs(np.diag(r))) < 1e-10 * np.max(np.abs(np.diag(r))):
        raise ValueError("the design is singular for a full quadratic model")
    h = np.sum(q**2, axis=1)
    beta = np.linalg.solve(r, q.T @ y)
    resid = y - X @ beta
    loo = resid / (1.0 - h)
    press = float(np.sum(loo**2))
    sst = float(np.sum((y - y.mean()) ** 2))
    return xr.Dataset(
        {
            "observed": ("run", y),
            "predicted": ("run", y - loo),
            "residual": ("run", loo),
            "leverage": ("run", h),
            "press": ((), press),
            "rmse": ((), float(np.sqrt(press / len(y)))),
            "pred_r2": ((), 1.0 - press / sst),
        },
        coords={"run": np.arange(1, len(y) + 1)},
        attrs={"method": "PRESS residuals e_i/(1-h_ii) of the full quadratic in coded units"},
    )


def compare_loo(gp: GPRegression, gp_loo: xr.Dataset | None = None) -> xr.Dataset:
    """LOO RMSE (and predicted R^2) of the GP beside the quadratic RSM, on the GP's own runs."""
    gl = loo_cv(gp) if gp_loo is None else gp_loo
    ql = quadratic_press(gp.x_coded, gp.y)
    sst = float(np.sum((gp.y - gp.y.mean()) ** 2))
    gp_press = float(np.sum(gl["residual"].values ** 2))
    return xr.Dataset(
        {
            "loo_rmse": ("surrogate", [float(gl["rmse"]), float(ql["rmse"])], {"units": gp.units}),
            "press": ("surrogate", [gp_press, float(ql["press"])]),
            "pred_r2": ("surrogate", [1 - gp_press / sst, float(ql["pred_r2"])]),
            "loo_residual": (("surrogate", "run"), np.vstack([gl["residual"].values, ql["residual"].values]),
                             {"units": gp.units}),
        },
        coords={"surrogate": ["gp", "quadratic_rsm"], "run": gl["run"].values},
        attrs={"gp_kernel": gp.kernel, "gp_seed": gp.seed,
               "note": "GP: hyper-parameters refitted per left-out run; RSM: PRESS residuals"},
    )
