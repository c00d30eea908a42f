"""Sequential (active) design for calibration: place each new batch of simulations where the GP is
most uncertain about matching the observation, refit, recalibrate, and stop when the posterior has
settled.

Loop (natural units outside, coded inside the GP):

1. a seeded Latin-hypercube start of ``n_initial`` runs in the box;
2. fit the GP (:func:`surrogate.gp.fit_gp`) to all runs so far, sample the posterior
   (:func:`calibrate`, short but converged-checked runs);
3. the next batch: the MAP (a verification run of the current best estimate) plus ``batch_size - 1``
   points maximising ``a(x) = s_f(x)^2 * N(y_obs; mu(x), s_f(x)^2 + s_obs^2 + s_sim^2)`` over candidates
   drawn from the posterior and the box: large where the GP is unsure (s_f) *and* plausibly matches the
   observation; the batch is spread by the kriging believer (the GP is conditioned on its own mean at
   each chosen point, hyper-parameters fixed, before the next is chosen);
4. stop when (a) the posterior-predictive mean is within ``tol`` of the observation, (b) the last
   simulation at the previous MAP is within ``tol`` of the observation, and (c) the posterior's 94 % HDI
   widths changed by less than ``shrink_rtol`` (relative, every parameter) since the previous iteration;
   or at ``max_runs``.

``simulate(x_natural (b, k), seed) -> y (b,)`` is any simulator (jaxdem, a user's DEM wrapper, a test
function).  Everything is seeded; the history is returned as an xarray Dataset.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import xarray as xr
from scipy.stats import qmc

from .posterior import calibrate, hdi

__all__ = ["ActiveResult", "acquisition", "sequential_calibration"]


def acquisition(mean, sd_f, observed, noise_var):
    """``s_f^2 * N(observed; mean, s_f^2 + noise_var)`` (elementwise)."""
    var = sd_f**2 + noise_var
    return sd_f**2 * np.exp(-0.5 * (observed - mean) ** 2 / var) / np.sqrt(2 * np.pi * var)


@dataclass
class ActiveResult:
    names: tuple
    x: np.ndarray            # (n_runs, k) natural units, in the order simulated
    y: np.ndarray            # (n_runs,)
    batch: np.ndarray        # (n_runs,) batch index (0 = initial design)
    history: xr.Dataset      # per iteration: n_runs, predictive mean/sd, HDI widths, MAP, sim at MAP, ...
    stopped: bool            # True if the stopping rule was met (else max_runs was reached)
    n_runs_needed: int       # runs simulated when the rule was met (or all runs)
    calibration: object = field(repr=False, default=None)  # the last Calibration
    gp: object = field(repr=False, default=None)

    def runs_dataset(self) -> xr.Dataset:
        ds = xr.Dataset({n: ("run", self.x[:, j]) for j, n in enumerate(self.names)},
                        coords={"run": np.arange(len(self.y))})
        ds["response"] = ("run", self.y)
        ds["batch"] = ("run", self.batch)
        return ds


def _believer_sd(gp, chosen_coded, cand_coded):
    """sd of the mean response at candidates after conditioning the GP on its own mean at ``chosen``."""
    from sklearn.gaussian_process import GaussianProcessRegressor

    X = np.vstack([gp.x_coded, chosen_coded])
    y = np.concatenate([gp.y, gp.predict_coded(chosen_coded)[0]])
    g = GaussianProcessRegressor(kernel=gp.gpr.kernel_, optimizer=None, normalize_y=False)
    # keep the original normalisation so the fitted kernel amplitudes stay meaningful
    mu, sc = float(np.atleast_1d(gp.gpr._y_train_mean)[0]), float(np.atleast_1d(gp.gpr._y_train_std)[0])
    g.fit(X, (y - mu) / sc)
    _, sd = g.predict(cand_coded, return_std=True)
    var = sd**2 * sc**2 - gp.noise_variance
    return np.sqrt(np.clip(var, 0, None))


def sequential_calibration(simulate, names, lower, upper, observed, *, observation_sd, n_observations=1,
                           n_initial=6, batch_size=3, max_runs=40, tol=0.5, shrink_rtol=0.1, seed=0,
                           kernel="quad+matern52", n_candidates=3000, sampler=None, log=print) -> ActiveResult:
    """Run the active-calibration loop (the steps of the module docstring); all values in natural units.

    Steps: the Latin-hypercube start, then per iteration :func:`_fit_and_sample` (GP and posterior),
    :func:`_assess` (the stopping rule, one history row) and :func:`_next_batch` (MAP + acquisition
    maximisers); the history as a Dataset (:func:`_history_dataset`).

    Parameters
    ----------
    simulate : callable
        ``simulate(x_natural (b, k), seed) -> y (b,)``.
    names, lower, upper
        The parameters and their box (natural units).
    observed, observation_sd, n_observations
        The observed response, the sd of one observation and their number (the likelihood uses sd^2 / n).
    n_initial, batch_size, max_runs : int
        Start design, simulations per batch, most simulations.
    tol, shrink_rtol : float
        The stopping rule's tolerance on the observation and on the relative HDI width change.
    seed, kernel, n_candidates, sampler
        Seed of everything; GP kernel; candidates per batch (half posterior draws, half uniform);
        emcee settings of each posterior.
    log : callable
        One line per iteration.

    Returns
    -------
    ActiveResult
        The runs, the history, whether the rule was met, the last GP and posterior.
    """
    names = tuple(names)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    rng, X, Y = _start(simulate, len(names), lower, upper, n_initial, batch_size, max_runs, int(seed))
    sampler = dict(n_ensembles=2, n_walkers=24, max_steps=4000) | dict(sampler or {})
    B = np.zeros(len(Y), int)
    obs_var = observation_sd**2 / n_observations
    rows, prev_w, sim_at_prev_map = [], None, np.nan
    stopped, needed, it = False, None, 0
    while True:
        t0 = time.time()
        gp, cal = _fit_and_sample(X, Y, lower, upper, names, observed, observation_sd, n_observations, kernel,
                                  int(seed), it, sampler)
        row, met = _assess(gp, cal, it, len(Y), observed, sim_at_prev_map, prev_w, tol, shrink_rtol, t0, log)
        rows.append(row)
        if met:
            stopped, needed = True, len(Y)
            break
        if len(Y) >= max_runs:
            break
        Xn = _next_batch(gp, cal, rng, lower, upper, min(batch_size, max_runs - len(Y)), n_candidates, observed,
                         obs_var)
        Yn = np.asarray(simulate(Xn, int(seed) + 1 + it), float).ravel()
        sim_at_prev_map = float(Yn[0])
        X, Y = np.vstack([X, Xn]), np.concatenate([Y, Yn])
        B = np.concatenate([B, np.full(len(Yn), it + 1)])
        prev_w = row["hdi_width"]
        it += 1
    hist = _history_dataset(rows, names, {
        "observed": observed, "observation_sd": observation_sd, "n_observations": n_observations, "tol": tol,
        "shrink_rtol": shrink_rtol, "seed": int(seed), "n_initial": n_initial, "batch_size": batch_size,
        "max_runs": max_runs, "kernel": kernel, "stopped": int(stopped)})
    return ActiveResult(names, X, Y, B, hist, stopped, needed if needed is not None else len(Y), cal, gp)


def _start(simulate, k: int, lower, upper, n_initial: int, batch_size: int, max_runs: int, seed: int):
    """Check the loop's sizes, then simulate the seeded Latin-hypercube start.

    Parameters
    ----------
    simulate, n_initial, batch_size, max_runs, seed
        As :func:`sequential_calibration`.
    k : int
        Number of parameters.
    lower, upper : numpy.ndarray
        The box.

    Returns
    -------
    tuple
        ``(the loop's random generator, start points (n_initial, k), their responses)``.
    """
    from surrogate.coding import decode

    if n_initial < k + 2:
        raise ValueError(f"n_initial must be >= {k + 2} for {k} parameters, got {n_initial}")
    if batch_size < 1 or max_runs < n_initial:
        raise ValueError("need batch_size >= 1 and max_runs >= n_initial")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7]))
    lhs = qmc.LatinHypercube(d=k, seed=rng).random(n_initial)
    X = decode(2 * lhs - 1, lower, upper)
    return rng, X, np.asarray(simulate(X, int(seed)), float).ravel()


def _fit_and_sample(X, Y, lower, upper, names, observed, observation_sd, n_observations, kernel, seed: int,
                    it: int, sampler: dict):
    """Fit the GP to all runs so far and sample the posterior (seeds ``seed + it``, ``seed + 1000 + it``).

    Parameters
    ----------
    X, Y : numpy.ndarray
        The runs so far (natural units) and their responses.
    lower, upper, names, observed, observation_sd, n_observations, kernel
        As :func:`sequential_calibration`.
    seed, it : int
        The loop's seed and the iteration.
    sampler : dict
        emcee settings.

    Returns
    -------
    tuple
        ``(GPRegression, Calibration)``.
    """
    from surrogate.gp import fit_gp

    gp = fit_gp(X, Y, lower, upper, names, kernel=kernel, seed=seed + it, n_restarts=1)
    cal = calibrate(gp, observed, observation_sd=observation_sd, n_observations=n_observations,
                    seed=seed + 1000 + it, **sampler)
    return gp, cal


def _assess(gp, cal, it: int, n_runs: int, observed: float, sim_at_prev_map: float, prev_w, tol: float,
            shrink_rtol: float, t0: float, log) -> tuple[dict, bool]:
    """One iteration's history row and log line, and whether the stopping rule is met.

    Parameters
    ----------
    gp, cal
        This iteration's GP and posterior.
    it, n_runs : int
        The iteration and the runs so far.
    observed : float
        The observed response.
    sim_at_prev_map : float
        The simulation at the previous MAP (NaN in the first iteration).
    prev_w : numpy.ndarray or None
        The previous HDI widths.
    tol, shrink_rtol : float
        The stopping rule's tolerances.
    t0 : float
        ``time.time()`` at the iteration's start.
    log : callable
        Gets the line.

    Returns
    -------
    tuple
        ``(row dict, rule met)``.
    """
    s = cal.samples
    w = np.array([np.diff(hdi(s[:, j]))[0] for j in range(s.shape[1])])
    pp = cal.predictive_samples
    pp_mean = float(pp.mean())
    shrink = np.nan if prev_w is None else float(np.max(np.abs(w - prev_w) / prev_w))
    ok_pp = abs(pp_mean - observed) <= tol
    ok_sim = np.isfinite(sim_at_prev_map) and abs(sim_at_prev_map - observed) <= tol
    ok_shrink = np.isfinite(shrink) and shrink < shrink_rtol
    row = dict(iteration=it, n_runs=n_runs, predictive_mean=pp_mean, predictive_sd=float(pp.std()),
               hdi_width=w, map=cal.map.copy(), sim_at_previous_map=sim_at_prev_map,
               max_rel_width_change=shrink, converged=int(cal.converged),
               gp_noise_sd=float(np.sqrt(gp.noise_variance)), seconds=time.time() - t0)
    log(f"iteration {it}: {n_runs} runs, predictive {pp_mean:.2f} +- {pp.std():.2f}, sim at previous MAP "
        f"{sim_at_prev_map:.2f}, HDI widths " + ", ".join(f"{v:.3g}" for v in w)
        + f", max rel. change {shrink:.2f}, sampler {'converged' if cal.converged else 'NOT converged'}")
    return row, bool(ok_pp and ok_sim and ok_shrink)


def _next_batch(gp, cal, rng, lower, upper, b: int, n_candidates: int, observed: float, obs_var: float):
    """The next batch: the MAP plus ``b - 1`` acquisition maximisers, spread by the kriging believer.

    Parameters
    ----------
    gp, cal
        This iteration's GP and posterior.
    rng : numpy.random.Generator
        The loop's random numbers (the candidates).
    lower, upper : numpy.ndarray
        The box.
    b : int
        Points in the batch.
    n_candidates : int
        Candidates: half posterior draws, half uniform in the box.
    observed, obs_var : float
        The observed response and its variance.

    Returns
    -------
    numpy.ndarray
        The batch (b, k) in natural units.
    """
    from surrogate.coding import code, decode

    s = cal.samples
    k = s.shape[1]
    # (with replacement only where the sampler kept fewer draws than that: an unconverged short run)
    cand = np.vstack([s[rng.choice(len(s), n_candidates // 2, replace=len(s) < n_candidates // 2)],
                      rng.uniform(lower, upper, (n_candidates - n_candidates // 2, k))])
    cand_c = code(cand, lower, upper)
    mu, sd = gp.predict_coded(cand_c)
    noise = obs_var + gp.noise_variance
    chosen = [code(cal.map[None], lower, upper)[0]]
    for _ in range(b - 1):
        sd_b = _believer_sd(gp, np.array(chosen), cand_c)
        a = acquisition(mu, sd_b, observed, noise)
        chosen.append(cand_c[int(np.argmax(a))])
    return decode(np.array(chosen), lower, upper)


def _history_dataset(rows: list, names: tuple, attrs: dict) -> xr.Dataset:
    """The loop's history, one row per iteration.

    Parameters
    ----------
    rows : list of dict
        From :func:`_assess`.
    names : tuple of str
        The parameters.
    attrs : dict
        The loop's settings.

    Returns
    -------
    xarray.Dataset
        dims ``iteration`` and ``parameter``.
    """
    return xr.Dataset(
        {
            "n_runs": ("iteration", [r["n_runs"] for r in rows]),
            "predictive_mean": ("iteration", [r["predictive_mean"] for r in rows]),
            "predictive_sd": ("iteration", [r["predictive_sd"] for r in rows]),
            "sim_at_previous_map": ("iteration", [r["sim_at_previous_map"] for r in rows]),
            "max_rel_width_change": ("iteration", [r["max_rel_width_change"] for r in rows]),
            "hdi_width": (("iteration", "parameter"), np.array([r["hdi_width"] for r in rows])),
            "map": (("iteration", "parameter"), np.array([r["map"] for r in rows])),
            "sampler_converged": ("iteration", [r["converged"] for r in rows]),
            "gp_noise_sd": ("iteration", [r["gp_noise_sd"] for r in rows]),
            "seconds": ("iteration", [r["seconds"] for r in rows]),
        },
        coords={"iteration": [r["iteration"] for r in rows], "parameter": list(names)},
        attrs=attrs,
    )
