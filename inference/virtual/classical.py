"""The classical calibration of Tao et al. (2023), automated, with the DEM in the loop.

Stages (every DEM run through :class:`~inference.virtual.lab.DemRunner`, every stage a Dataset):

1. **Plackett-Burman** screening of the nine parameters plus the paper's two dummy columns
   (:func:`surrogate.designs.plackett_burman`, 12 runs + 3 centre points = 15) at the paper's levels
   (:func:`~inference.virtual.lab.pb_factors`); the response of a run is the mean over its replicate
   piles (the paper: mean of 5 EDEM runs); main-effects ANOVA (:func:`surrogate.screening.analyze_pb`,
   curvature pooled as the paper's Table 3, plus the centre-point curvature test); significant: p < 0.05.
   If fewer than three parameters are significant the next ones by p are added up to three (a
   Box-Behnken design needs three), and the result says so.
2. **Steepest ascent**, the paper's rule: equal steps across the PB box (6 steps,
   :func:`surrogate.designs.steepest_ascent_path`; each significant factor from the level that lowers the
   angle to the one that raises it, by the sign of its PB effect; the others at the PB centre), run in
   DEM batches in path order and stopped after the batch in which the angle reaches the observed value;
   the step closest to it (:func:`surrogate.ascent.ascent_table`) is the centre of the next design.
3. **Box-Behnken** around that step (:func:`surrogate.designs.box_behnken`, 5 centre points: 17 runs for
   three factors) with the relative widths of the paper's Table 5 (BBD range / PB range per factor,
   computed from the bundled tables: 0.4 for S5, S6, S7), moved inside the PB box where it would stick out.
4. **Quadratic RSM** (:func:`surrogate.rsm.fit_quadratic`) on the replicate means and **target
   optimisation** to the observed angle (:func:`surrogate.optimize.optimize_target`: the best point and the
   solution set, the iso-surface inside the box).
5. **Verification**: the optimum (other parameters at the PB centre) simulated on ``verify_replicates``
   new packings; the paper's relative error ``100 |mean - observed| / observed``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import xarray as xr

from .lab import ANGLE, DENSITY, PARAMETER_NAMES, DemRunner, design_frame, pb_centre, pb_factors

__all__ = ["ClassicalResult", "classical_procedure", "bbd_relative_widths", "expected_classical_runs"]

N_ASCENT_STEPS = 6  # Table 4


def bbd_relative_widths() -> dict:
    """(BBD high - low) / (PB high - low) of the paper's Table 5 factors, from the bundled tables."""
    from surrogate.paper_data import bbd_factors, pb_levels_used

    lv = pb_levels_used()
    return {f.name: (f.high - f.low) / float(lv["high"].sel(factor=f.name) - lv["low"].sel(factor=f.name))
            for f in bbd_factors()}


def expected_classical_runs(replicates: int, verify_replicates: int, n_factors: int = 3) -> dict:
    """DEM piles of the classical path (the ascent at most its 6 steps)."""
    from pyDOE3 import bbdesign

    n_bbd = int(np.asarray(bbdesign(n_factors, center=5)).shape[0])
    return {"plackett_burman": 15 * replicates, "steepest_ascent (at most)": N_ASCENT_STEPS * replicates,
            "box_behnken": n_bbd * replicates, "verification": verify_replicates}


@dataclass
class ClassicalResult:
    stages: dict                 # name -> xr.Dataset (pb_design, pb_runs, pb_screening, ascent, ascent_runs,
    #                              bbd_design, bbd_runs, rsm, solution_set, verification)
    screening: object            # surrogate.screening.ScreeningResult
    significant: list
    ascent: pd.DataFrame
    bbd_factors: list
    rsm: object                  # surrogate.rsm.QuadraticRSM
    solution: object             # surrogate.optimize.TargetSolution
    estimate: dict               # all nine parameters
    verification: dict
    runs: dict                   # stage -> DEM piles
    dem_seconds: dict            # stage -> DEM wall seconds (from the stores)
    seconds: float               # wall time of the procedure in this process (analysis + any simulation)
    notes: list = field(default_factory=list)

    @property
    def total_runs(self) -> int:
        return int(sum(self.runs.values()))


def _response(ds, var=ANGLE):
    """Replicate mean per run (NaN piles left out) and the number of measured piles."""
    v = ds[var].values.astype(float)
    n = np.isfinite(v).sum(1)
    with np.errstate(invalid="ignore"):
        m = np.where(n > 0, np.nansum(v, 1) / np.maximum(n, 1), np.nan)
    return m, n


def _piles(ds) -> int:
    return int(ds.sizes["run"] * ds.sizes["replicate"])


def _dem_seconds(ds) -> float:
    return float(ds["wall_seconds"].sum()) if "wall_seconds" in ds else float("nan")


def _light(ds: xr.Dataset) -> xr.Dataset:
    """A stage's runs without the stored pile geometry (that stays in the campaign store)."""
    return ds.drop_vars([v for v in ("final_sphere_position", "sphere_radius") if v in ds]).drop_dims(
        [d for d in ("sphere", "xyz") if d in ds.dims], errors="ignore")


@dataclass
class _Record:
    """What the stages collect, in stage order: notes, stage Datasets, DEM piles and DEM seconds per stage."""

    notes: list = field(default_factory=list)
    stages: dict = field(default_factory=dict)
    runs: dict = field(default_factory=dict)
    dem_seconds: dict = field(default_factory=dict)

    def dem(self, stage: str, ds: xr.Dataset) -> None:
        """Count a stage's DEM piles and DEM wall seconds (from its store)."""
        self.runs[stage], self.dem_seconds[stage] = _piles(ds), _dem_seconds(ds)


def classical_procedure(runner: DemRunner, observed: float, *, replicates: int = 2, verify_replicates: int = 3,
                        levels: str = "table2", seed: int = 0, alpha: float = 0.05, n_starts: int = 50,
                        n_iso: int = 2000, log=print) -> ClassicalResult:
    """Run the classical procedure against the observed angle (the stages of the module docstring).

    Stages: :func:`_screening_stage`, :func:`_ascent_stage`, :func:`_box_behnken_stage`,
    :func:`_response_surface_stage`, :func:`_verification_stage`.

    Parameters
    ----------
    runner : DemRunner
        The DEM (one resumable store per stage).
    observed : float
        The lab's repose angle (deg).
    replicates, verify_replicates : int
        Piles per design run; piles at the optimum.
    levels : str
        The PB levels (:func:`~inference.virtual.lab.pb_factors`).
    seed : int
        Seed of the designs' run order and of the optimiser.
    alpha : float
        Significance level named in the log.
    n_starts, n_iso : int
        Optimiser starts and iso-surface points (:func:`surrogate.optimize.optimize_target`).
    log : callable
        Progress lines.

    Returns
    -------
    ClassicalResult
        Every stage's Dataset, the fitted objects, the estimate and its verification.
    """
    t0 = time.perf_counter()
    rec = _Record()
    factors = pb_factors(levels)
    box = {f.name: f for f in factors}
    centre = pb_centre(levels)
    scr, eff, sig, chosen = _screening_stage(runner, factors, replicates, seed, alpha, log, rec)
    asc, best_point, best = _ascent_stage(runner, box, eff, chosen, centre, observed, replicates,
                                          max(1, runner.batch_size // replicates), log, rec)
    bbd_f, bbd, yb, ok = _box_behnken_stage(runner, box, chosen, centre, best_point, best, replicates, seed, rec)
    rsm, sol = _response_surface_stage(bbd, yb, ok, bbd_f, observed, seed, n_starts, n_iso, rec)
    estimate = {**centre, **sol.best}
    ver = _verification_stage(runner, estimate, sol, observed, verify_replicates, log, rec)
    return ClassicalResult(stages=rec.stages, screening=scr, significant=sig, ascent=asc, bbd_factors=bbd_f,
                           rsm=rsm, solution=sol, estimate=estimate, verification=ver, runs=rec.runs,
                           dem_seconds=rec.dem_seconds, seconds=time.perf_counter() - t0, notes=rec.notes)


def _screening_stage(runner: DemRunner, factors: list, replicates: int, seed: int, alpha: float, log,
                     rec: _Record):
    """1. Plackett-Burman: design, DEM, main-effects screening, the three factors to carry on.

    Parameters
    ----------
    runner, replicates, seed, alpha, log
        As :func:`classical_procedure`.
    factors : list of Factor
        The nine parameters at the PB levels.
    rec : _Record
        Collects the notes, stages (``pb_design``, ``pb_runs``, ``pb_screening``) and piles.

    Returns
    -------
    tuple
        ``(screening, effects of the nine, significant names, chosen names in the paper's order)``.
    """
    from surrogate.coding import Factor
    from surrogate.designs import plackett_burman
    from surrogate.screening import analyze_pb

    box = {f.name: f for f in factors}
    pb = plackett_burman(factors, n_center=3, n_dummy=2, seed=seed)
    nat = pb["natural"].values
    names_pb = [str(f) for f in pb.factor.values]
    cols = [names_pb.index(n) for n in PARAMETER_NAMES]
    ds = runner.run("pb", "pb", design_frame(nat[:, cols], PARAMETER_NAMES, {}, 0), replicates)
    y, n_ok = _response(ds)
    all_factors = factors + [Factor(n, -1.0, 1.0, "-") for n in names_pb if n not in box]
    keep = n_ok > 0
    if keep.all():
        scr = analyze_pb(nat, y, all_factors, response="repose_angle")
    else:  # 12 factorial runs are needed for 11 columns: without a run, screen the nine without the dummies
        rec.notes.append(f"PB runs {np.flatnonzero(~keep).tolist()} gave no measurable pile: left out, and the two "
                         "dummy columns dropped from the screening model")
        scr = analyze_pb(nat[keep][:, cols], y[keep], factors, response="repose_angle")
    pb["repose_angle"] = ("run", y, {"units": "degree",
                                     "long_name": "mean silhouette angle over the replicate piles"})
    pb["piles_measured"] = ("run", n_ok)
    rec.stages["pb_design"] = pb
    rec.stages["pb_runs"] = _light(ds)
    rec.stages["pb_screening"] = scr.to_dataset()
    rec.dem("plackett_burman", ds)
    eff = scr.effects.loc[[n for n in PARAMETER_NAMES]]
    sig = [n for n in scr.significant if n in PARAMETER_NAMES]
    log(f"  PB: significant (p < {alpha}): {sig or 'none'}; curvature p {scr.curvature['p']:.3g}")
    chosen = list(sig)
    if len(chosen) < 3:
        extra = [n for n in eff.sort_values("p").index if n not in chosen][: 3 - len(chosen)]
        rec.notes.append(f"screening found {len(sig)} significant parameter(s) ({', '.join(sig) or 'none'}); "
                         f"a Box-Behnken design needs three: added {', '.join(extra)} (next smallest p)")
        chosen += extra
    chosen = [n for n in PARAMETER_NAMES if n in chosen]  # paper order
    return scr, eff, sig, chosen


def _ascent_stage(runner: DemRunner, box: dict, eff: pd.DataFrame, chosen: list, centre: dict, observed: float,
                  replicates: int, per_batch: int, log, rec: _Record):
    """2. Steepest ascent: equal steps, run in batches until the observed angle is reached; the closest step.

    Parameters
    ----------
    runner, observed, replicates, log
        As :func:`classical_procedure`.
    box : dict
        Name -> PB factor.
    eff : pandas.DataFrame
        The screening effects (their signs give the directions).
    chosen : list of str
        The factors of the path.
    centre : dict
        The PB centre (the other parameters).
    per_batch : int
        Path points per DEM batch.
    rec : _Record
        Collects the notes, stages (``ascent``, ``ascent_runs``) and piles.

    Returns
    -------
    tuple
        ``(ascent table, natural values of the closest step, its index)``.
    """
    from surrogate.ascent import ascent_table
    from surrogate.designs import steepest_ascent_path

    directions = [1 if eff.loc[n, "effect"] >= 0 else -1 for n in chosen]
    pts = steepest_ascent_path([box[n] for n in chosen], N_ASCENT_STEPS, directions=directions)["natural"].values
    plan = design_frame(pts, chosen, centre, 0)  # the whole path sets the store's one time step
    done = 0
    while done < len(pts):
        done = min(len(pts), done + per_batch)
        ds_a = runner.run("ascent", "ascent", plan.iloc[:done], replicates, plan=plan)
        ya, _ = _response(ds_a)
        if np.nanmax(ya) >= observed:
            break
    fin = np.isfinite(ya)
    if not fin.any():
        raise RuntimeError("no ascent step gave a measurable pile")
    if not fin.all():
        rec.notes.append(f"ascent steps {(np.flatnonzero(~fin) + 1).tolist()} gave no measurable pile "
                         "(not candidates)")
    asc_df = pd.DataFrame(pts[:done], columns=chosen).assign(repose_angle=np.where(fin, ya, 1e9))
    asc = ascent_table(asc_df, chosen, "repose_angle", observed)
    asc["repose_angle"] = ya
    asc.loc[~fin, ["relative_error_signed_percent", "relative_error_percent"]] = np.nan
    best = int(np.flatnonzero(asc["best"].to_numpy())[0])
    if np.nanmax(ya) < observed:
        rec.notes.append(f"the steepest-ascent path never reached the observed {observed:.2f} deg "
                         f"(max {np.nanmax(ya):.2f}); the closest step is step {best + 1}")
    elif ya[0] >= observed:
        rec.notes.append(f"the first ascent step is already at or above the observed angle ({ya[0]:.2f} deg)")
    log(f"  ascent: {done} of {len(pts)} steps, closest step {best + 1} ({ya[best]:.2f} deg)")
    rec.stages["ascent"] = _ascent_dataset(asc, box, chosen, directions, observed, len(pts), per_batch)
    rec.stages["ascent_runs"] = _light(ds_a)
    rec.dem("steepest_ascent", ds_a)
    return asc, pts[best], best


def _ascent_dataset(asc: pd.DataFrame, box: dict, chosen: list, directions: list, observed: float,
                    steps_planned: int, per_batch: int) -> xr.Dataset:
    """The ascent stage as a Dataset (dim ``run`` = the steps run; ``factor`` = the path factors).

    Parameters
    ----------
    asc : pandas.DataFrame
        The ascent table (one row per step run).
    box : dict
        Name -> PB factor (units).
    chosen, directions : list
        The path factors and their directions (+1 / -1).
    observed : float
        The target angle.
    steps_planned, per_batch : int
        Recorded in the attrs.

    Returns
    -------
    xarray.Dataset
        Natural values, angle, relative errors, ``best``, ``direction`` and the rule in the attrs.
    """
    done = len(asc)
    asc_ds = xr.Dataset({n: ("run", asc[n].to_numpy(), {"units": box[n].units}) for n in chosen},
                        coords={"run": np.arange(1, done + 1)})
    for c in ("repose_angle", "relative_error_signed_percent", "relative_error_percent"):
        asc_ds[c] = ("run", asc[c].to_numpy(), {"units": "degree" if c == "repose_angle" else "percent"})
    asc_ds["best"] = ("run", asc["best"].to_numpy().astype(int))
    asc_ds["direction"] = ("factor", directions)
    asc_ds = asc_ds.assign_coords(factor=chosen)
    asc_ds.attrs.update(rule="equal coded steps across the PB box (Tao et al. 2023, Table 4), stopped after the "
                             "batch in which the angle reached the observed value; best = smallest relative error",
                        observed=observed, steps_planned=steps_planned, steps_run=done, batch_points=per_batch)
    return asc_ds


def _bbd_factors(box: dict, chosen: list, best_point, notes: list) -> tuple[list, dict, float]:
    """The Box-Behnken box: the paper's relative widths around the closest ascent step, inside the PB box.

    Parameters
    ----------
    box : dict
        Name -> PB factor.
    chosen : list of str
        The BBD factors.
    best_point : array_like
        Natural values of the closest ascent step (in ``chosen`` order).
    notes : list
        Collects what was moved or assumed.

    Returns
    -------
    tuple
        ``(BBD factors, relative widths of Table 5, their mean for any other factor)``.
    """
    from surrogate.coding import Factor

    rel = bbd_relative_widths()
    rel_default = float(np.mean(list(rel.values())))
    bbd_f = []
    for j, n in enumerate(chosen):
        f = box[n]
        w = rel.get(n, rel_default) * (f.high - f.low)
        c = float(best_point[j])
        lo, hi = c - w / 2, c + w / 2
        if lo < f.low or hi > f.high:
            shift = (f.low - lo) if lo < f.low else (f.high - hi)
            notes.append(f"BBD range of {n} [{lo:.4g}, {hi:.4g}] moved by {shift:+.4g} to stay inside the PB box")
            lo, hi = lo + shift, hi + shift
        if n not in rel:
            notes.append(f"{n} is not a factor of the paper's Table 5: its BBD width is the mean relative width "
                         f"{rel_default:.2f}")
        bbd_f.append(Factor(n, lo, hi, f.units))
    return bbd_f, rel, rel_default


def _box_behnken_stage(runner: DemRunner, box: dict, chosen: list, centre: dict, best_point, best: int,
                       replicates: int, seed: int, rec: _Record):
    """3. Box-Behnken around the closest ascent step, simulated.

    Parameters
    ----------
    runner, replicates, seed
        As :func:`classical_procedure` (the design's run order uses ``seed + 1``).
    box, chosen, best_point
        As :func:`_bbd_factors`.
    centre : dict
        The PB centre (the other parameters).
    best : int
        Index of the closest ascent step (recorded).
    rec : _Record
        Collects the notes, stages (``bbd_design``, ``bbd_runs``) and piles.

    Returns
    -------
    tuple
        ``(BBD factors, design Dataset, replicate-mean angles, runs with a measured pile)``.
    """
    from surrogate.designs import box_behnken

    bbd_f, rel, rel_default = _bbd_factors(box, chosen, best_point, rec.notes)
    bbd = box_behnken(bbd_f, n_center=5, seed=seed + 1)
    ds_b = runner.run("bbd", "bbd", design_frame(bbd["natural"].values, chosen, centre, 0), replicates)
    yb, nb = _response(ds_b)
    _retry_unmeasured(runner, bbd["natural"].values, chosen, centre, replicates, yb, nb, rec)
    ok = nb > 0
    if not ok.all():
        rec.notes.append(f"BBD runs {np.flatnonzero(~ok).tolist()} had no measurable pile and were left out of "
                         "the fit")
    bbd["repose_angle"] = ("run", yb, {"units": "degree",
                                       "long_name": "mean silhouette angle over the replicate piles"})
    bbd["relative_width"] = ("factor", [rel.get(n, rel_default) for n in chosen])
    bbd.attrs.update(centre_from_ascent_step=best + 1, widths="paper Table 5 range / PB range per factor")
    rec.stages["bbd_design"] = bbd
    rec.stages["bbd_runs"] = _light(ds_b)
    rec.dem("box_behnken", ds_b)
    return bbd_f, bbd, yb, ok


#: run ids of the BBD's retries (kept apart from the Bayesian retries' ids in the same seed block)
RETRY_RUN_OFFSET = 900


def _retry_unmeasured(runner: DemRunner, points, chosen: list, centre: dict, replicates: int, yb, nb,
                      rec: _Record, attempts: int = 2) -> None:
    """BBD runs without any measurable pile simulated again on new packings (stores ``bbd_retryK``, at most
    ``attempts``; as the Bayesian loop does), so that a few flat piles do not leave the quadratic model
    unestimable.  ``yb`` and ``nb`` are updated in place; nothing runs when every run was measured.

    Parameters
    ----------
    runner, replicates
        As :func:`classical_procedure` (the retries use per-run packings, seed block ``retry``).
    points : numpy.ndarray
        The BBD's natural points (runs, factors).
    chosen, centre
        The BBD's factors; the other parameters.
    yb, nb : numpy.ndarray
        Replicate-mean angle and measured piles per run.
    rec : _Record
        Collects a note per retry and the retries' piles (``box_behnken_retries``).
    attempts : int
        Retries at most.
    """
    import dataclasses

    retry = dataclasses.replace(runner, packing="per_run")
    for k in range(attempts):
        bad = np.flatnonzero(nb == 0)
        if not bad.size:
            return
        d = design_frame(points[bad], chosen, centre, RETRY_RUN_OFFSET)
        d["run"] = RETRY_RUN_OFFSET + bad
        ds_r = retry.run(f"bbd_retry{k}", "retry", d, replicates)
        y_r, n_r = _response(ds_r)
        yb[bad], nb[bad] = y_r, n_r
        rec.notes.append(f"BBD runs {bad.tolist()} had no measurable pile: simulated again on new packings "
                         f"(retry {k + 1})")
        n0, s0 = rec.runs.get("box_behnken_retries", 0), rec.dem_seconds.get("box_behnken_retries", 0.0)
        rec.runs["box_behnken_retries"] = n0 + _piles(ds_r)
        rec.dem_seconds["box_behnken_retries"] = s0 + _dem_seconds(ds_r)


def _response_surface_stage(bbd: xr.Dataset, yb, ok, bbd_f: list, observed: float, seed: int, n_starts: int,
                            n_iso: int, rec: _Record):
    """4. Quadratic RSM on the replicate means and target optimisation to the observed angle.

    Parameters
    ----------
    bbd, yb, ok, bbd_f
        From :func:`_box_behnken_stage`.
    observed, seed, n_starts, n_iso
        As :func:`classical_procedure`.
    rec : _Record
        Collects the notes and stages (``rsm``, ``solution_set``).

    Returns
    -------
    tuple
        ``(QuadraticRSM, TargetSolution)``.
    """
    from surrogate.optimize import optimize_target
    from surrogate.rsm import fit_quadratic

    rsm = fit_quadratic(bbd["natural"].values[ok], yb[ok], bbd_f, response="repose_angle")
    rec.stages["rsm"] = rsm.to_dataset()
    lo_d, hi_d = float(np.min(yb[ok])), float(np.max(yb[ok]))
    kw = {}
    if not lo_d < observed < hi_d:
        kw = dict(low=min(lo_d, observed) - 1.0, high=max(hi_d, observed) + 1.0)
        rec.notes.append(f"the observed {observed:.2f} deg lies outside the BBD responses [{lo_d:.2f}, "
                         f"{hi_d:.2f}]: desirability limits widened by 1 deg")
    sol = optimize_target(rsm, observed, seed=seed, n_starts=n_starts, n_iso=n_iso, **kw)
    if not sol.reachable:
        rec.notes.append("the RSM does not reach the observed angle inside the BBD box: optimum = closest "
                         "approach, empty solution set")
    sset = sol.to_dataset()
    sset.attrs["ranges"] = str(sol.ranges)
    rec.stages["solution_set"] = sset
    return rsm, sol


def _verification_stage(runner: DemRunner, estimate: dict, sol, observed: float, verify_replicates: int, log,
                        rec: _Record) -> dict:
    """5. The optimum (other parameters at the PB centre) on new packings; the paper's relative error.

    Parameters
    ----------
    runner, observed, verify_replicates, log
        As :func:`classical_procedure`.
    estimate : dict
        All nine parameters.
    sol : TargetSolution
        The optimum (its predicted angle is recorded).
    rec : _Record
        Collects the stage ``verification`` and its piles.

    Returns
    -------
    dict
        Angle mean, sd and n, bulk density mean, relative error (%), the RSM's prediction.
    """
    ds_v = runner.run("verify", "verify", design_frame(np.array([[estimate[n] for n in PARAMETER_NAMES]]),
                                                      PARAMETER_NAMES, {}, 0), verify_replicates)
    va = ds_v[ANGLE].values[0].astype(float)
    vd = ds_v[DENSITY].values[0].astype(float)
    vm = float(np.nanmean(va))
    ver = {"angle_mean": vm, "angle_sd": float(np.nanstd(va, ddof=1)) if np.isfinite(va).sum() > 1 else np.nan,
           "angle_n": int(np.isfinite(va).sum()), "bulk_density_mean": float(np.nanmean(vd)),
           "relative_error_percent": 100.0 * abs(vm - observed) / observed,
           "rsm_predicted": float(sol.best_predicted)}
    vds = _light(ds_v)
    vds.attrs.update({f"verification_{k}": v for k, v in ver.items()})
    rec.stages["verification"] = vds
    rec.dem("verification", ds_v)
    log("  RSM optimum " + ", ".join(f"{n}={v:.4g}" for n, v in sol.best.items())
        + f"; verification {vm:.2f} deg vs observed {observed:.2f} ({ver['relative_error_percent']:.1f} %)")
    return ver
