"""The Bayesian calibration with the DEM in the loop, on the same virtual lab as the classical one.

1. **Active loop** (:func:`inference.calibration.active.sequential_calibration`, unchanged): a seeded
   Latin-hypercube start of ``n_initial`` points in the PB box of the calibrated factors (default the
   paper's three, the others held at the PB centre as the classical procedure holds its insignificant
   ones), then batches of ``points_per_batch`` points (= one batched DEM call of ``batch_size`` piles):
   the current MAP plus acquisition maximisers; stop on that module's rule (posterior predictive and the
   simulation at the previous MAP within 0.5 deg of the observation, HDI widths settled) or at
   ``max_points``.  Every point is simulated on ``replicates`` packings through the campaign stores
   (``bayes_NN.nc``, one per DEM call), and the loop is driven by the replicate-mean silhouette angle.
   After an interruption the loop is replayed: finished batches are read from their stores (the
   replay is deterministic; a store whose points differ from the replayed ones is refused).
2. **Final posteriors** on all runs, the GP fitted to every replicate pile (so its white-noise term is
   the pile-to-pile scatter, estimated from the replicates; the pooled replicate s.d. is reported beside
   it): (a) the angle alone (:func:`inference.calibration.calibrate`), (b) angle + bulk density
   (:func:`inference.virtual.joint.calibrate_joint`, a second GP with its own noise).  Likelihood
   variance of each observed mean: lab s.d.^2 / n_lab + GP variance of the mean response; the simulation
   scatter is NOT added again (the lab's piles are simulated: their s.d. already is that scatter).
   With a model-discrepancy term (``discrepancy``: the lab is another code, :mod:`.discrepancy`) both
   posteriors are computed a second time (keys ``angle|discrepancy``, ``angle+density|discrepancy``) on the
   same GPs, a bias ``delta_q ~ N(0, s_delta_q^2)`` on each observed mean marginalised analytically (adds
   ``s_delta_q^2`` to its likelihood variance).  The active loop is driven by the posterior without it
   (the loop only chooses where to simulate; both posteriors share its runs).
3. **Posterior predictive check** per posterior without the discrepancy term (the ones with it get no DEM
   check of their own: their question is the coverage of their HDIs): DEM runs at ``ppc_draws`` posterior draws (one new
   packing each) and at the MAP (``verify_replicates`` packings); the fraction of the draws' piles within
   the observed mean +- 2 s.d. (lab s.d. of one pile).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from .lab import ANGLE, BAYES_FACTORS, DENSITY, DemRunner, design_frame, pb_centre, pb_factors

__all__ = ["BayesianResult", "bayesian_procedure", "expected_bayesian_runs", "QUICK_SAMPLER", "DEFAULT_SAMPLER",
           "POSTERIORS", "DISCREPANCY_POSTERIORS", "with_discrepancy"]

#: the final posteriors without a discrepancy term (each gets a posterior predictive check in the DEM)
POSTERIORS = ("angle", "angle+density")
#: the same with the model-discrepancy term (computed when ``discrepancy`` is given)
DISCREPANCY_POSTERIORS = ("angle|discrepancy", "angle+density|discrepancy")


def with_discrepancy(key: str) -> str:
    """The key of posterior ``key`` with the discrepancy term."""
    return f"{key}|discrepancy"

#: emcee settings inside the active loop (as sequential_calibration's defaults) and for the final posteriors
DEFAULT_SAMPLER = {"loop": dict(n_ensembles=2, n_walkers=24, max_steps=4000),
                   "final": dict(n_ensembles=4, max_steps=20000)}
QUICK_SAMPLER = {"loop": dict(n_ensembles=2, n_walkers=16, max_steps=400, check_every=100, min_steps=100),
                 "final": dict(n_ensembles=2, n_walkers=16, max_steps=400, check_every=100, min_steps=100,
                               n_predictive=500)}


def expected_bayesian_runs(replicates: int, n_initial: int, max_points: int, ppc_draws: int,
                           verify_replicates: int, n_posteriors: int = 2) -> dict:
    return {"start design": n_initial * replicates, "acquisition (at most)": (max_points - n_initial) * replicates,
            "posterior predictive draws": n_posteriors * ppc_draws,
            "at the MAP": n_posteriors * verify_replicates}


@dataclass
class BayesianResult:
    names: tuple
    active: object                 # inference.calibration.active.ActiveResult
    runs_ds: xr.Dataset            # all loop piles: dims run, replicate
    gps: dict                      # response -> surrogate.gp.GPRegression (on replicate piles)
    calibrations: dict             # "angle" / "angle+density" -> Calibration
    ppc: dict                      # same keys -> xr.Dataset
    pooled_sd: dict                # response -> pooled replicate s.d.
    runs: dict                     # stage -> DEM piles
    dem_seconds: dict
    seconds: float
    stages: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)

    @property
    def total_runs(self) -> int:
        return int(sum(self.runs.values()))


def _pooled_sd(v):
    """Pooled within-point s.d. of (points, replicates) values (NaN ignored)."""
    ss, df = 0.0, 0
    for row in np.asarray(v, float):
        r = row[np.isfinite(row)]
        if r.size > 1:
            ss += float(((r - r.mean()) ** 2).sum())
            df += r.size - 1
    return float(np.sqrt(ss / df)) if df else float("nan"), df


def _piles_xy(ds, names, var):
    R = ds.sizes["replicate"]
    X = np.repeat(np.column_stack([ds[n].values for n in names]), R, axis=0)
    y = ds[var].values.astype(float).reshape(-1)
    ok = np.isfinite(y)
    return X[ok], y[ok]


def bayesian_procedure(runner: DemRunner, lab: xr.Dataset, *, names=BAYES_FACTORS, levels: str = "table2",
                       replicates: int = 2, n_initial: int = 8, max_points: int = 24, ppc_draws: int = 8,
                       verify_replicates: int = 3, seed: int = 0, sampler: dict | None = None,
                       kernel: str = "quad+matern52", discrepancy: dict | None = None, log=print) -> BayesianResult:
    """Run the Bayesian procedure against the lab observation (the stages of the module docstring).

    Stages: the active loop (:func:`_active_loop`, its DEM calls gathered by :func:`_loop_runs`), the final
    posteriors (:func:`_final_posteriors`), the posterior predictive check (:func:`_posterior_predictive`)
    and the stage Datasets (:func:`_stage_datasets`).

    Parameters
    ----------
    runner : DemRunner
        The DEM (one resumable store per DEM call).
    lab : xarray.Dataset
        The lab observation (``repose_angle_mean``, ``_sd``, ``_n``; the same for ``bulk_density``).
    names : sequence of str
        The calibrated parameters (the others at the PB centre).
    levels : str
        The PB levels (:func:`~inference.virtual.lab.pb_factors`): the box of the calibrated parameters.
    replicates : int
        Piles per point of the loop.
    n_initial, max_points : int
        Start design and the most points of the loop.
    ppc_draws, verify_replicates : int
        Posterior draws simulated (one pile each) and piles at the MAP, per posterior.
    seed : int
        Seed of the loop, the GPs, the samplers and the draws.
    sampler : dict, optional
        ``{"loop": ..., "final": ...}`` emcee settings (default :data:`DEFAULT_SAMPLER`).
    kernel : str
        GP kernel.
    discrepancy : dict, optional
        ``{"repose_angle": s_delta, "bulk_density": s_delta}`` (response units): also compute both posteriors
        with a model-discrepancy bias of that s.d. (:data:`DISCREPANCY_POSTERIORS`); None (default): not.
    log : callable
        Progress lines.

    Returns
    -------
    BayesianResult
        The loop, the GPs, the posteriors (two, or four with ``discrepancy``), the checks of the two without
        it, DEM piles and seconds per stage.
    """
    t0 = time.perf_counter()
    names = tuple(names)
    sampler = {**DEFAULT_SAMPLER, **(sampler or {})}
    box = {f.name: f for f in pb_factors(levels)}
    lower = np.array([box[n].low for n in names])
    upper = np.array([box[n].high for n in names])
    fixed = pb_centre(levels)
    obs = {q: (float(lab[f"{q}_mean"]), float(lab[f"{q}_sd"]), int(lab[f"{q}_n"]))
           for q in ("repose_angle", DENSITY)}
    notes: list = []
    sim = _LoopSimulator(runner, names, fixed, replicates, notes)
    res = _active_loop(sim, names, lower, upper, obs["repose_angle"], n_initial=n_initial,
                       per_batch=max(1, runner.batch_size // replicates), max_points=max_points, seed=seed,
                       kernel=kernel, sampler=sampler["loop"], log=log)
    runs_ds, runs, dem_s = _loop_runs(sim.calls, sim.retries, replicates)
    gps, pooled, cals = _final_posteriors(runs_ds, names, lower, upper, obs, kernel, seed, sampler["final"], log,
                                          notes, discrepancy)
    ppc, ds_d, ds_m = _posterior_predictive(runner, {k: cals[k] for k in POSTERIORS}, names, fixed, obs, ppc_draws,
                                            verify_replicates, seed, log, runs, dem_s)
    if not res.stopped:
        notes.append(f"the active loop did NOT meet its stopping rule within {max_points} points")
    return BayesianResult(names=names, active=res, runs_ds=runs_ds, gps=gps, calibrations=cals, ppc=ppc,
                          pooled_sd=pooled, runs=runs, dem_seconds=dem_s, seconds=time.perf_counter() - t0,
                          stages=_stage_datasets(runs_ds, res, ds_d, ds_m), notes=notes)


class _LoopSimulator:
    """The active loop's simulator: each call is one DEM call (store ``bayes_NN``) of the points on
    ``replicates`` packings; the loop sees the replicate-mean angle.  A point without any measurable pile is
    simulated again on new packings (twice at most; stores ``bayes_NN_retryK``), even in shared (quick) mode.

    Parameters
    ----------
    runner : DemRunner
        The DEM.
    names : tuple of str
        The calibrated parameters (columns of the points).
    fixed : dict
        The other parameters.
    replicates : int
        Piles per point.
    notes : list
        Collects a note per retry.
    """

    def __init__(self, runner: DemRunner, names: tuple, fixed: dict, replicates: int, notes: list):
        self.runner, self.names, self.fixed, self.replicates, self.notes = runner, names, fixed, replicates, notes
        self.retry_runner = dataclasses.replace(runner, packing="per_run")  # new packings even in shared mode
        self.calls: list = []    # one Dataset per DEM call of the loop
        self.retries: list = []  # one Dataset per retry

    def __call__(self, x, call_seed):
        """Simulate the points ``x`` (b, k); return their replicate-mean angles (b,)."""
        i = len(self.calls)
        offset = sum(c.sizes["run"] for c in self.calls)
        ds = self.runner.run(f"bayes_{i:02d}", "bayes", design_frame(x, self.names, self.fixed, offset),
                             self.replicates)
        self.calls.append(ds)
        v = ds[ANGLE].values.astype(float)
        for attempt in range(2):  # a point without any measurable pile is simulated again on new packings
            bad = np.flatnonzero(~np.isfinite(v).any(1))
            if not bad.size:
                break
            d = design_frame(x[bad], self.names, self.fixed, offset)
            d["run"] = offset + bad
            ds_r = self.retry_runner.run(f"bayes_{i:02d}_retry{attempt}", "retry", d, self.replicates)
            self.retries.append(ds_r)
            self.notes.append(f"batch {i}: point(s) {bad.tolist()} gave no measurable pile; simulated again on "
                              "new packings")
            v[bad] = np.where(np.isfinite(v[bad]), v[bad], ds_r[ANGLE].values.astype(float))
        if not np.isfinite(v).any(1).all():
            raise RuntimeError(f"Bayesian batch {i}: no measurable pile at point(s) "
                               f"{np.flatnonzero(~np.isfinite(v).any(1)).tolist()} after two retries")
        return np.nanmean(v, 1)


def _active_loop(sim: _LoopSimulator, names: tuple, lower, upper, angle_obs: tuple, *, n_initial: int,
                 per_batch: int, max_points: int, seed: int, kernel: str, sampler: dict, log):
    """1. The active loop (:func:`inference.calibration.active.sequential_calibration`) on the angle.

    Parameters
    ----------
    sim : _LoopSimulator
        The simulator (it keeps the DEM calls).
    names, lower, upper
        The calibrated parameters and their box.
    angle_obs : tuple
        The lab angle's (mean, sd, n).
    n_initial, per_batch, max_points, seed, kernel
        The loop's start design, points per batch, most points, seed and GP kernel.
    sampler : dict
        emcee settings inside the loop (the simulation scatter is not added: the lab's sd is that scatter).
    log : callable
        Progress lines (indented).

    Returns
    -------
    ActiveResult
        The loop's result.
    """
    from inference.calibration.active import sequential_calibration

    a_mean, a_sd, a_n = angle_obs
    return sequential_calibration(sim, names, lower, upper, a_mean, observation_sd=a_sd, n_observations=a_n,
                                  n_initial=n_initial, batch_size=per_batch, max_runs=max_points, seed=seed,
                                  kernel=kernel, sampler={**sampler, "simulation_variance": 0.0},
                                  log=lambda s: log("  " + s))


def _loop_runs(calls: list, retries: list, replicates: int) -> tuple[xr.Dataset, dict, dict]:
    """All piles of the loop in one Dataset, and the DEM piles and seconds of its stages.

    Parameters
    ----------
    calls, retries : list of xarray.Dataset
        The loop's DEM calls and retries (:class:`_LoopSimulator`).
    replicates : int
        Piles per point.

    Returns
    -------
    tuple
        ``(runs Dataset (dims run, replicate; design_run, batch), piles per stage, DEM seconds per stage)``.
    """
    parts = calls + retries
    runs_ds = xr.concat(parts, dim="run", data_vars="all", coords="minimal", compat="override", join="outer",
                        combine_attrs="override")
    runs_ds = runs_ds.assign_coords(run=np.arange(runs_ds.sizes["run"]))
    runs_ds["design_run"] = ("run", np.concatenate([c["run"].values for c in parts]))
    runs_ds["batch"] = ("run", np.concatenate([np.full(c.sizes["run"], i) for i, c in enumerate(calls)]
                                              + [np.full(c.sizes["run"], -1) for c in retries]))
    runs_ds["batch"].attrs["long_name"] = ("active-loop batch (0 = start design, -1 = retry of an unmeasurable "
                                           "point)")
    runs = {"start design": int(calls[0].sizes["run"] * replicates),
            "acquisition": int(sum(c.sizes["run"] for c in calls[1:]) * replicates)}
    dem_s = {"start design": float(calls[0]["wall_seconds"].sum()),
             "acquisition": float(sum(float(c["wall_seconds"].sum()) for c in calls[1:]))}
    if retries:
        runs["retries"] = int(sum(c.sizes["run"] for c in retries) * replicates)
        dem_s["retries"] = float(sum(float(c["wall_seconds"].sum()) for c in retries))
    return runs_ds, runs, dem_s


def _final_posteriors(runs_ds: xr.Dataset, names: tuple, lower, upper, obs: dict, kernel: str, seed: int,
                      final_sampler: dict, log, notes: list,
                      discrepancy: dict | None = None) -> tuple[dict, dict, dict]:
    """2. GPs on every replicate pile (angle, bulk density) and the posteriors on the angle and on both.

    Parameters
    ----------
    runs_ds : xarray.Dataset
        All piles of the loop (:func:`_loop_runs`).
    names, lower, upper
        The calibrated parameters and their box.
    obs : dict
        Quantity -> the lab's (mean, sd, n).
    kernel, seed
        GP kernel; seed of the GPs (the samplers use ``seed + 7``).
    final_sampler : dict
        emcee settings.
    log : callable
        Progress lines.
    notes : list
        Collects a note per unconverged posterior.
    discrepancy : dict, optional
        Quantity -> s_delta: also the posteriors with the discrepancy term (:func:`posteriors_on`).

    Returns
    -------
    tuple of dict
        ``(GPs by quantity, pooled replicate sd by quantity, Calibrations by key)``.
    """
    from surrogate.gp import fit_gp

    gps, pooled = {}, {}
    units = {"repose_angle": "degree", DENSITY: "kg m-3"}
    for q, var in (("repose_angle", ANGLE), (DENSITY, DENSITY)):
        X, y = _piles_xy(runs_ds, names, var)
        gps[q] = fit_gp(X, y, lower, upper, names, kernel=kernel, seed=seed, response=q, units=units[q])
        pooled[q] = _pooled_sd(runs_ds[var].values)[0]
        log(f"  GP {q}: noise sd {np.sqrt(gps[q].noise_variance):.3g} {units[q]}, pooled replicate sd "
            f"{pooled[q]:.3g}")
    cals = posteriors_on(gps, obs, seed, final_sampler)
    if discrepancy is not None:
        d = posteriors_on(gps, obs, seed, final_sampler, discrepancy)
        cals.update({with_discrepancy(k): c for k, c in d.items()})
        log("  posteriors with the model-discrepancy term: s_delta " + ", ".join(
            f"{q} {float(v):.3g}" for q, v in discrepancy.items()))
    for k, c in cals.items():
        if not c.converged:
            notes.append(f"posterior '{k}' NOT converged: " + "; ".join(c.messages))
    return gps, pooled, cals


def posteriors_on(gps: dict, obs: dict, seed: int, final_sampler: dict, discrepancy: dict | None = None) -> dict:
    """The posteriors ``"angle"`` and ``"angle+density"`` on the GPs, with a model-discrepancy s.d. per quantity
    (``discrepancy``, marginalised analytically) or without one (None: the likelihood of the no-discrepancy
    study exactly).

    Parameters
    ----------
    gps : dict
        Quantity -> GP (``repose_angle``, ``bulk_density``).
    obs : dict
        Quantity -> the lab's (mean, sd, n).
    seed : int
        The samplers use ``seed + 7``.
    final_sampler : dict
        emcee settings.
    discrepancy : dict, optional
        Quantity -> s_delta.

    Returns
    -------
    dict
        ``"angle"``, ``"angle+density"`` -> Calibration.
    """
    from inference.calibration import calibrate

    from .joint import calibrate_joint

    a_mean, a_sd, a_n = obs["repose_angle"]
    d = {"repose_angle": 0.0, DENSITY: 0.0, **{k: float(v) for k, v in (discrepancy or {}).items()}}
    return {
        "angle": calibrate(gps["repose_angle"], a_mean, observation_sd=a_sd, n_observations=a_n,
                           simulation_variance=0.0, seed=seed + 7, discrepancy_sd=d["repose_angle"], **final_sampler),
        "angle+density": calibrate_joint(
            [gps["repose_angle"], gps[DENSITY]], [a_mean, obs[DENSITY][0]],
            [a_sd**2 / a_n, obs[DENSITY][1] ** 2 / obs[DENSITY][2]], simulation_variances=0.0,
            responses=["repose_angle", DENSITY], units=["degree", "kg m-3"], seed=seed + 7,
            discrepancy_sds=[d["repose_angle"], d[DENSITY]], **final_sampler),
    }


def _posterior_predictive(runner: DemRunner, cals: dict, names: tuple, fixed: dict, obs: dict, ppc_draws: int,
                          verify_replicates: int, seed: int, log, runs: dict, dem_s: dict):
    """3. DEM piles at posterior draws (one new packing each) and at the MAP of each posterior.

    Parameters
    ----------
    runner : DemRunner
        The DEM (stores ``ppc_draws``, ``ppc_map``).
    cals : dict
        The posteriors (:func:`_final_posteriors`).
    names, fixed
        The calibrated parameters; the others.
    obs : dict
        Quantity -> the lab's (mean, sd, n).
    ppc_draws, verify_replicates, seed
        As :func:`bayesian_procedure`.
    log : callable
        Progress lines.
    runs, dem_s : dict
        DEM piles and seconds per stage (the two checks are added).

    Returns
    -------
    tuple
        ``(check Dataset per posterior, the draws' runs, the MAPs' runs)``.
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 29]))
    draws, maps = [], []
    for k, c in cals.items():
        s = c.samples
        draws.append(s[rng.choice(len(s), ppc_draws, replace=len(s) < ppc_draws)])
        maps.append(c.map)
    d_all = np.vstack(draws)
    ds_d = runner.run("ppc_draws", "ppc", design_frame(d_all, names, fixed, 0), 1)
    ds_m = runner.run("ppc_map", "ppc", design_frame(np.vstack(maps), names, fixed, 500), verify_replicates)
    runs["posterior predictive draws"] = int(ds_d.sizes["run"])
    dem_s["posterior predictive draws"] = float(ds_d["wall_seconds"].sum())
    runs["at the MAP"] = int(ds_m.sizes["run"] * verify_replicates)
    dem_s["at the MAP"] = float(ds_m["wall_seconds"].sum())
    ppc = {}
    for i, k in enumerate(cals):
        sl = slice(i * ppc_draws, (i + 1) * ppc_draws)
        ppc[k] = _ppc_dataset(k, names, d_all[sl], maps[i], ds_d, ds_m, sl, i, obs, verify_replicates, seed)
        log(f"  PPC {k}: {ppc[k].attrs['fraction_angle_within_2sd']:.2f} of {ppc_draws} draws' angles within "
            f"+-2 sd; MAP {ppc[k].attrs['map_angle_mean']:.2f} deg")
    return ppc, ds_d, ds_m


def _ppc_dataset(key: str, names: tuple, draws, map_point, ds_d: xr.Dataset, ds_m: xr.Dataset, sl: slice, i: int,
                 obs: dict, verify_replicates: int, seed: int) -> xr.Dataset:
    """One posterior's check: the draws' piles and whether each lies within the observed mean +- 2 lab s.d.

    Parameters
    ----------
    key : str
        The posterior's name.
    names : tuple of str
        The calibrated parameters.
    draws, map_point : numpy.ndarray
        Its draws (ppc_draws, k) and its MAP (k,).
    ds_d, ds_m : xarray.Dataset
        The piles at all draws and at all MAPs.
    sl : slice
        This posterior's rows of ``ds_d``.
    i : int
        This posterior's row of ``ds_m``.
    obs : dict
        Quantity -> the lab's (mean, sd, n).
    verify_replicates, seed : int
        Piles at the MAP; the seed (recorded).

    Returns
    -------
    xarray.Dataset
        dims ``draw`` and ``replicate``; the fractions within +-2 s.d. in the attrs.
    """
    (a_mean, a_sd, _), (d_mean, d_sd, _) = obs["repose_angle"], obs[DENSITY]
    ang = ds_d[ANGLE].values[sl, 0].astype(float)
    den = ds_d[DENSITY].values[sl, 0].astype(float)
    in_a = np.abs(ang - a_mean) <= 2 * a_sd
    in_d = np.abs(den - d_mean) <= 2 * d_sd
    ma = ds_m[ANGLE].values[i].astype(float)
    md = ds_m[DENSITY].values[i].astype(float)
    p = xr.Dataset(
        {**{n: ("draw", draws[:, j]) for j, n in enumerate(names)},
         "repose_angle": ("draw", ang, {"units": "degree", "long_name": "simulated silhouette angle at the draw"}),
         DENSITY: ("draw", den, {"units": "kg m-3"}),
         "angle_within_2sd": ("draw", in_a.astype(int)), "density_within_2sd": ("draw", in_d.astype(int)),
         **{f"map_{n}": ((), float(map_point[j])) for j, n in enumerate(names)},
         "map_repose_angle": ("replicate", ma, {"units": "degree"}),
         "map_bulk_density": ("replicate", md, {"units": "kg m-3"})},
        coords={"draw": np.arange(len(draws)), "replicate": np.arange(verify_replicates)})
    p.attrs.update(posterior=key, observed_angle_mean=a_mean, observed_angle_sd=a_sd, observed_density_mean=d_mean,
                   observed_density_sd=d_sd, fraction_angle_within_2sd=float(np.mean(in_a)),
                   fraction_density_within_2sd=float(np.mean(in_d)),
                   fraction_both_within_2sd=float(np.mean(in_a & in_d)),
                   map_angle_mean=float(np.nanmean(ma)), map_density_mean=float(np.nanmean(md)),
                   rule="piles at posterior draws (1 new packing each) within observed mean +- 2 lab s.d.",
                   seed=int(seed))
    return p


def _stage_datasets(runs_ds: xr.Dataset, res, ds_d: xr.Dataset, ds_m: xr.Dataset) -> dict:
    """The stage Datasets, the runs without the stored pile geometry (that stays in the campaign stores).

    Parameters
    ----------
    runs_ds : xarray.Dataset
        All piles of the loop.
    res : ActiveResult
        The loop (its history).
    ds_d, ds_m : xarray.Dataset
        The piles of the posterior predictive check.

    Returns
    -------
    dict
        ``bayes_runs``, ``bayes_history``, ``bayes_ppc_draws_runs``, ``bayes_ppc_map_runs``.
    """
    stages = {"bayes_runs": runs_ds.drop_vars([v for v in ("final_sphere_position", "sphere_radius")
                                               if v in runs_ds]),
              "bayes_history": res.history, "bayes_ppc_draws_runs": ds_d, "bayes_ppc_map_runs": ds_m}
    for k in list(stages):
        if k.endswith("_runs"):
            stages[k] = stages[k].drop_vars([v for v in ("final_sphere_position", "sphere_radius") if v in stages[k]])
            stages[k] = stages[k].drop_dims([d for d in ("sphere", "xyz") if d in stages[k].dims], errors="ignore")
    return stages
