"""The calibration loop of ``demcal fit``: the DEM in the loop until the posterior is stable or the budget spent.

1. **Start**: a seeded Latin hypercube of ``n_initial`` points in the box of the calibrated factors.
2. **Each iteration**, on every pile simulated so far (one pile per point, its own packing):
   one GP per observable (:func:`surrogate.gp.fit_gp`; its white-noise term is the piles' scatter), the
   correlation of the observables of one pile (:func:`inference.fit.likelihood.pile_correlation`: the lab's
   piles and the simulated piles' residuals, pooled, Ledoit-Wolf), the posterior under the correlated Gaussian
   likelihood of the lab's means (:class:`~inference.fit.likelihood.CorrelatedGaussianLikelihood`, emcee).
3. **Next batch** (``batch`` points, sized to the workers): the MAP (a check of the current estimate), then the
   maximisers of ``a(x) = p(x | lab) * sum_q s_q(x)^2 / V_q(x)``: the posterior density (surrogate means) times
   the surrogates' variance relative to each observable's likelihood variance ``V_q``: where the posterior has
   mass and the surrogates are unsure, a new pile informs the posterior most.  The batch is spread by the
   kriging believer (each GP conditioned on its own mean at the points already chosen).  Candidates: half
   posterior draws, half uniform in the box.
4. **Stop** when the posterior is stable: for ``patience`` iterations in a row, every parameter's 94 % HDI width
   changed by less than ``stop_rtol`` (relative) and its median by less than ``stop_shift`` HDI widths; or when
   the budget (piles, optionally CPU-hours) is spent.  Then the final posterior with the full sampler.

State on disk (``out``): the runs store, ``plan.csv`` (every planned point, written before it is simulated),
``history.nc`` (one row per iteration) and ``settings.json`` (what identifies the fit), each written
atomically: a killed fit rerun with the same settings simulates every pile once and goes on where it was.
Seeds: the start design ``[seed, 7]``, iteration ``i``'s GPs ``seed + i``, posterior ``seed + 1000 + i``,
candidates ``[seed, 11, i]``, the final posterior ``seed + 5000``.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from .likelihood import CorrelatedGaussianLikelihood, pile_correlation, standardised_residuals
from .observables import OBSERVABLES

__all__ = ["FitSettings", "FitResult", "FitMismatch", "run_fit", "LOOP_SAMPLER", "FINAL_SAMPLER", "QUICK_SAMPLER"]

#: emcee inside the loop (short, checked) and for the final posterior
LOOP_SAMPLER = dict(n_ensembles=2, n_walkers=24, max_steps=3000, check_every=200, min_steps=200, tau_factor=30.0,
                    n_predictive=400)
FINAL_SAMPLER = dict(n_ensembles=4, n_walkers=32, max_steps=20000, n_predictive=4000)
#: short chains for checks and tests (``--sampler quick``): the verdict still says whether they converged
QUICK_SAMPLER = dict(n_ensembles=2, n_walkers=16, max_steps=400, check_every=100, min_steps=100, tau_factor=10.0,
                     n_predictive=300)


class FitMismatch(ValueError):
    """``--out`` holds a fit of other settings."""


@dataclass
class FitSettings:
    """What a calibration is: the factors (:class:`surrogate.coding.Factor`), the observables, the budget, ..."""

    factors: list
    observables: tuple
    budget: int
    batch: int = 2
    n_initial: int | None = None
    priors: dict = field(default_factory=dict)
    discrepancy: dict = field(default_factory=dict)
    seed: int = 0
    stop_rtol: float = 0.1
    stop_shift: float = 0.25
    patience: int = 2
    cpu_hours: float | None = None
    kernel: str = "quad+matern52"
    n_candidates: int = 2000
    loop_sampler: dict = field(default_factory=lambda: dict(LOOP_SAMPLER))
    final_sampler: dict = field(default_factory=lambda: dict(FINAL_SAMPLER))
    #: how the GPs' hyper-parameters enter (the key's name is historical: it began with the length scales):
    #: "integrated": each GP's length scales integrated over (:func:`surrogate.gp.integrate_length_scales`; the
    #: plug-in GP under-stated its error at the SBC truths, issue #38); "sampled": the same in the loop, and for
    #: the final posterior every hyper-parameter sampled (:func:`surrogate.gp.sample_hyperparameters`);
    #: "fitted": taken as known
    length_scales: str = "integrated"
    #: the GPs' errors across observables: "correlated" as the piles (the likelihood's ``R o s s'``, issue #38) or
    #: "independent" (the fit before 2026-12-25); changes the posteriors only, so not part of the identity
    surrogate_errors: str = "correlated"
    #: the likelihood's form (:data:`inference.fit.likelihood.FORMS`): "gaussian" (the density) or
    #: "implausibility" (history matching's: the surrogates' variance does not penalise a region through the
    #: log-determinant, issue #38); changes the posteriors only, so not part of the identity
    likelihood: str = "gaussian"

    def __post_init__(self):
        k = len(self.factors)
        from surrogate.gp import HYPERPARAMETERS, KERNELS

        if self.kernel not in KERNELS:
            raise ValueError(f"kernel {self.kernel!r} is not known: allowed {', '.join(KERNELS)}")
        from .likelihood import FORMS

        if self.likelihood not in FORMS:
            raise ValueError(f"likelihood {self.likelihood!r} is not known: allowed {', '.join(FORMS)}")
        if self.surrogate_errors not in ("correlated", "independent"):
            raise ValueError(f"surrogate_errors {self.surrogate_errors!r} is not known: allowed correlated, "
                             f"independent")
        if self.length_scales not in HYPERPARAMETERS:
            raise ValueError(f"length_scales {self.length_scales!r} is not known: allowed {', '.join(HYPERPARAMETERS)}")
        if k < 1:
            raise ValueError("at least one factor to calibrate is needed")
        if int(self.batch) < 1:
            raise ValueError(f"batch {self.batch} is out of range: allowed >= 1")
        if self.n_initial is None:
            self.n_initial = int(np.ceil(max(k + 2, 3 * k) / self.batch) * self.batch)
        if int(self.n_initial) < k + 2:
            raise ValueError(f"initial design {self.n_initial} is out of range: allowed >= {k + 2} for {k} factors")
        if int(self.budget) < int(self.n_initial):
            raise ValueError(f"budget {self.budget} is out of range: allowed >= the initial design's "
                             f"{self.n_initial} piles")

    @property
    def names(self) -> tuple:
        return tuple(f.name for f in self.factors)

    @property
    def lower(self) -> np.ndarray:
        return np.array([f.low for f in self.factors], float)

    @property
    def upper(self) -> np.ndarray:
        return np.array([f.high for f in self.factors], float)

    def identity(self) -> dict:
        """The fields that identify a fit's store and plan (not the budget, which a rerun may raise)."""
        return {"factors": [[f.name, float(f.low), float(f.high)] for f in self.factors],
                "observables": list(self.observables), "batch": int(self.batch), "n_initial": int(self.n_initial),
                "priors": {k: list(map(float, v)) for k, v in sorted(self.priors.items())},
                "discrepancy": {k: float(v) for k, v in sorted(self.discrepancy.items())}, "seed": int(self.seed),
                "kernel": self.kernel, "length_scales": self.length_scales}


@dataclass
class FitResult:
    settings: FitSettings
    calibration: object
    history: xr.Dataset
    plan: pd.DataFrame
    runs: xr.Dataset
    X: np.ndarray
    Y: np.ndarray
    stopped_by: str
    converged: bool
    gps: list = field(repr=False, default_factory=list)
    correlation: np.ndarray | None = None

    @property
    def piles(self) -> int:
        return int(len(self.X))

    @property
    def cpu_hours(self) -> float:
        return _cpu_hours(self.runs)


# -- state on disk ---------------------------------------------------------------------------------------

def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def check_state(out: Path, identity: dict) -> None:
    """Refuse (:class:`FitMismatch`) an ``out`` whose ``settings.json`` differs from ``identity``."""
    p = out / "settings.json"
    if not p.exists():
        return
    have = {"length_scales": "fitted", **json.loads(p.read_text())}  # fits before the option took them as fitted
    diff = [k for k in sorted(set(have) | set(identity)) if have.get(k) != identity.get(k)]
    if diff:
        k = diff[0]
        raise FitMismatch(f"{out} holds a fit of other settings ({k}: stored {have.get(k)!r}, asked "
                          f"{identity.get(k)!r}); use another --out or the same settings")


def _load_plan(out: Path, names) -> pd.DataFrame:
    p = out / "plan.csv"
    if not p.exists():
        return pd.DataFrame(columns=["run", "batch", *names])
    return pd.read_csv(p)


def _load_history(out: Path) -> list:
    p = out / "history.json"
    return json.loads(p.read_text()) if p.exists() else []


# -- one iteration ---------------------------------------------------------------------------------------

def pile_values(runs: xr.Dataset, plan: pd.DataFrame, names, observables) -> tuple[np.ndarray, np.ndarray]:
    """``X`` (piles, k) and ``Y`` (piles, m) of the plan's runs, in the plan's order (one replicate each); a run
    the store lacks (its pile failed: :meth:`inference.fit.simulator.CampaignSimulator.failed_runs`) has NaN
    observables, so no surrogate uses it, and its planned point as ``X``."""
    ids = plan["run"].to_numpy()
    runs = runs.reindex(run=ids)
    ds = runs.isel(replicate=0)
    stored = [np.asarray(ds[n].values, float) for n in names]  # NaN where the pile failed: its planned point
    X = np.column_stack([np.where(np.isfinite(v), v, plan[n].to_numpy(float)) for v, n in zip(stored, names)])
    cols = []
    for q in observables:
        if q in ds:
            cols.append(np.asarray(ds[q].values, float))
        elif q == "bulk_density":
            from inference.virtual.lab import settled_bulk_density

            cols.append(np.asarray(settled_bulk_density(runs).isel(replicate=0), float))
        else:
            raise ValueError(f"the simulated piles have no {q!r}")
    return X, np.column_stack(cols)


def fit_surrogates(X, Y, settings: FitSettings, it: int, final: bool = False) -> list:
    """One GP per observable on its finite piles (``final``: for the final posterior)."""
    from surrogate.gp import fit_gp, with_hyperparameters

    how = "integrated" if settings.length_scales == "sampled" and not final else settings.length_scales
    gps = []
    for j, q in enumerate(settings.observables):
        ok = np.isfinite(Y[:, j])
        if ok.sum() < len(settings.names) + 2:
            raise RuntimeError(f"only {int(ok.sum())} of {len(Y)} simulated piles measured {q!r} (the others too "
                               f"flat to measure): too few for its surrogate")
        gp = fit_gp(X[ok], Y[ok, j], settings.lower, settings.upper, settings.names, kernel=settings.kernel,
                    seed=int(settings.seed) + it, n_restarts=2, response=q, units=OBSERVABLES[q].units)
        gps.append(with_hyperparameters(gp, how, seed=int(settings.seed) + 7919 * (j + 1) + it))
    return gps


def simulated_residuals(gps, X, Y) -> np.ndarray:
    """The simulated piles' residuals about their GPs' means, standardised (rows finite in every observable)."""
    R = np.column_stack([Y[:, j] - gp.predict(X)[0] for j, gp in enumerate(gps)])
    return standardised_residuals(R)


def fit_likelihood(X, Y, lab, settings: FitSettings, it: int, final: bool = False):
    """``(likelihood, gps, correlation)`` of the piles so far: iteration ``it``'s GPs (``final``: the fit's last)."""
    gps = fit_surrogates(X, Y, settings, it, final)
    lab_res = standardised_residuals(lab.values) if lab.values is not None and len(lab.values) >= 3 else None
    R, _ = pile_correlation(lab_res, simulated_residuals(gps, X, Y))
    disc = [float(settings.discrepancy.get(q, 0.0)) for q in settings.observables]
    lik = CorrelatedGaussianLikelihood(gps, lab, R, disc, form=settings.likelihood,
                                       surrogate_correlation=settings.surrogate_errors == "correlated")
    return lik, gps, R


def posterior(X, Y, lab, settings: FitSettings, it: int, sampler: dict, seed: int | None = None,
              final: bool = False):
    """``(Calibration, gps, correlation)`` of the piles so far (``final``: the fit's last posterior)."""
    from inference.calibration.posterior import calibrate_likelihood

    lik, gps, R = fit_likelihood(X, Y, lab, settings, it, final)
    cal = calibrate_likelihood(lik, priors=dict(settings.priors), seed=int(settings.seed) + 1000 + it if seed is None
                               else seed, created_by="inference.fit.run_fit", **sampler)
    return cal, gps, R


def summarise(cal, it: int, piles: int, cpu_hours: float, seconds: float) -> dict:
    """One history row: medians, HDIs, MAP, sampler verdict."""
    from inference.calibration.posterior import hdi

    s = cal.samples
    h = np.array([hdi(s[:, j]) for j in range(s.shape[1])])
    return {"iteration": it, "piles": int(piles), "cpu_hours": float(cpu_hours), "median": np.median(s, 0).tolist(),
            "hdi_low": h[:, 0].tolist(), "hdi_high": h[:, 1].tolist(), "hdi_width": (h[:, 1] - h[:, 0]).tolist(),
            "map": np.asarray(cal.map, float).tolist(), "sampler_converged": bool(cal.converged),
            "seconds": float(seconds)}


def is_stable(rows: list, rtol: float, patience: int, shift: float = 0.25) -> bool:
    """The last ``patience`` rows each changed by less than ``rtol`` (HDI widths, relative) and ``shift`` (medians,
    in HDI widths)."""
    if len(rows) < patience + 1:
        return False
    for a, b in zip(rows[-patience - 1:-1], rows[-patience:]):
        w0, w1 = np.array(a["hdi_width"]), np.array(b["hdi_width"])
        dm = np.abs(np.array(b["median"]) - np.array(a["median"]))
        if not (np.all(np.abs(w1 - w0) < rtol * w0) and np.all(dm < shift * w1)):
            return False
    return True


#: posterior mass (fraction of draws) farther than :data:`UNSUPPORTED_RADIUS` (coded units) from every pile that
#: gets a pile of its own in the next batch: there the surrogates extrapolate, and a pile confirms or removes it
UNSUPPORTED_MASS, UNSUPPORTED_RADIUS = 0.01, 0.5


def unsupported_mode(cal, piles_coded, lo, hi, *, mass: float = UNSUPPORTED_MASS,
                     radius: float = UNSUPPORTED_RADIUS):
    """The most probable posterior draw (coded units) farther than ``radius`` from every pile, where at least
    ``mass`` of the draws are that far; else None.  (blind_A, 60 piles: ~1-2 % of the draws sat in the untested
    corner friction_pp 0.6, rolling friction 0.17, a mode made only by the GPs' extrapolation.)"""
    from surrogate.coding import code

    draws, lp = code(np.asarray(cal.samples, float), lo, hi), np.asarray(cal.log_prob_samples, float)
    if len(draws) > 5000:  # an evenly thinned subset is plenty for a 1 % mass
        keep = np.linspace(0, len(draws) - 1, 5000).astype(int)
        draws, lp = draws[keep], lp[keep]
    P = np.atleast_2d(np.asarray(piles_coded, float))
    d = np.sqrt(((draws[:, None, :] - P[None, :, :]) ** 2).sum(-1)).min(1)
    far = d > radius
    if far.mean() < mass:
        return None
    return draws[far][int(np.argmax(lp[far]))]


def next_batch(cal, gps, settings: FitSettings, it: int, b: int) -> np.ndarray:
    """The MAP, a pile at posterior mass no pile supports (:func:`unsupported_mode`, if any) and acquisition
    maximisers to make ``b`` (module docstring), natural units ``(b, k)``."""
    from inference.calibration.active import _believer_sd
    from surrogate.coding import code, decode

    rng = np.random.default_rng([int(settings.seed), 11, int(it)])
    lo, hi, s = settings.lower, settings.upper, cal.samples
    half = settings.n_candidates // 2
    cand = np.vstack([s[rng.choice(len(s), half, replace=len(s) < half)],
                      rng.uniform(lo, hi, (settings.n_candidates - half, len(lo)))])
    lik = cal.likelihood
    logp = cal.prior.logpdf(cand) + lik.loglike(cand)
    w = np.exp(logp - np.max(logp))
    base = [c.observation_variance + c.discrepancy_variance for c in lik.components]
    cand_c = code(cand, lo, hi)
    chosen = [code(np.asarray(cal.map, float)[None], lo, hi)[0]]
    piles = max(gps, key=lambda g: len(g.x_coded)).x_coded  # every pile (an observable may miss some)
    lonely = unsupported_mode(cal, piles, lo, hi) if b > 1 else None
    if lonely is not None:
        chosen.append(lonely)
    for _ in range(b - len(chosen)):
        info = np.zeros(len(cand))
        for gp, v0 in zip(gps, base):
            sd = _believer_sd(gp, np.array(chosen), cand_c)
            info += sd**2 / (v0 + sd**2)
        chosen.append(cand_c[int(np.argmax(w * info))])
    return decode(np.array(chosen), lo, hi)


#: Latin hypercubes drawn for the start design; the least correlated is kept
START_CANDIDATES = 500


def start_design(settings: FitSettings) -> np.ndarray:
    """The seeded Latin-hypercube start, natural units: of :data:`START_CANDIDATES` hypercubes the one whose
    factors are least correlated (|r| <~ 0.07 for 9 runs in 3 factors), so no two factors' effects are
    confounded by the design (a plain 9-run hypercube in 3 factors drew |r| = 0.79, and the surrogates then
    gave one factor's effect to the other)."""
    from scipy.stats import qmc

    from surrogate.coding import decode

    rng = np.random.default_rng(np.random.SeedSequence([int(settings.seed), 7]))
    k, n = len(settings.names), int(settings.n_initial)
    best, worst = None, np.inf
    for _ in range(START_CANDIDATES):
        u = qmc.LatinHypercube(d=k, seed=rng).random(n)
        r = np.abs(np.corrcoef(u.T) - np.eye(k)).max() if k > 1 else 0.0
        if r < worst:
            best, worst = u, r
    return decode(2 * best - 1, settings.lower, settings.upper)


def _cpu_hours(runs: xr.Dataset) -> float:
    if "cpu_seconds" not in runs:
        return float("nan")
    return float(np.nansum(runs["cpu_seconds"].values)) / 3600.0


def _append(plan: pd.DataFrame, X: np.ndarray, batch: int, names) -> pd.DataFrame:
    start = int(plan["run"].max()) + 1 if len(plan) else 0
    new = pd.DataFrame(X, columns=list(names))
    new.insert(0, "batch", batch)
    new.insert(0, "run", np.arange(start, start + len(X)))
    return pd.concat([plan, new], ignore_index=True) if len(plan) else new


# -- the loop ----------------------------------------------------------------------------------------------

def run_fit(simulator, lab, settings: FitSettings, out, *, progress: bool = True, log=None) -> FitResult:
    """Run (or resume) the calibration into ``out`` (module docstring).  ``simulator(plan, new_points)`` returns
    the runs Dataset of the plan (:class:`inference.fit.simulator.CampaignSimulator`); ``lab`` a
    :class:`inference.fit.lab.Lab` restricted to ``settings.observables``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    check_state(out, settings.identity())
    _write_text(out / "settings.json", json.dumps(settings.identity(), indent=1, sort_keys=True))
    plan, rows = _load_plan(out, settings.names), _load_history(out)
    if not len(plan):
        plan = _append(plan, start_design(settings), 0, settings.names)
        _write_text(out / "plan.csv", plan.to_csv(index=False))
    bar = _bar(settings, progress)
    try:
        stopped_by, runs, X, Y = _iterate(simulator, lab, settings, out, plan, rows, bar, log)
    finally:
        bar.close()
    plan = _load_plan(out, settings.names)
    cal, gps, R = posterior(X, Y, lab, settings, len(rows), settings.final_sampler, seed=int(settings.seed) + 5000,
                            final=True)
    converged = stopped_by == "stable" and bool(cal.converged)
    return FitResult(settings, cal, _history_dataset(rows, settings), plan, runs, X, Y, stopped_by, converged, gps, R)


def _bar(settings, progress):
    from tqdm.auto import tqdm

    return tqdm(total=int(settings.budget), desc="demcal fit: piles", unit="pile", disable=not progress,
                dynamic_ncols=True)


def _iterate(simulator, lab, settings, out, plan, rows, bar, log):
    """Simulate what the plan lacks, update the posterior, plan the next batch; until stable or spent."""
    while True:
        it = int(plan["batch"].max())
        done = rows[-1]["piles"] if rows else 0
        bar.n = done  # the piles already stored (a resumed fit starts where it stopped)
        bar.refresh()
        new = len(plan) - done
        runs = simulator(plan, new if new > 0 else None)
        X, Y = pile_values(runs, plan, settings.names, settings.observables)
        bar.n = len(plan)
        bar.refresh()
        cpu = _cpu_hours(runs)
        if not rows or rows[-1]["iteration"] < it:
            t0 = time.time()
            cal, gps, _ = posterior(X, Y, lab, settings, it, settings.loop_sampler)
            rows.append(summarise(cal, it, len(plan), cpu, time.time() - t0))
            _write_text(out / "history.json", json.dumps(rows, indent=1))
        else:  # resumed after the history was written but before the next batch was planned
            cal, gps, _ = posterior(X, Y, lab, settings, it, settings.loop_sampler)
        bar.set_postfix_str("HDI widths " + ", ".join(f"{n} {w:.3g}" for n, w in
                                                       zip(settings.names, rows[-1]["hdi_width"])))
        if log is not None:
            log(f"iteration {it}: {len(plan)} piles, HDI widths {np.round(rows[-1]['hdi_width'], 4).tolist()}")
        stopped_by = _stop_reason(rows, settings, len(plan), cpu)
        if stopped_by:
            return stopped_by, runs, X, Y
        b = min(int(settings.batch), int(settings.budget) - len(plan))
        plan = _append(plan, next_batch(cal, gps, settings, it, b), it + 1, settings.names)
        _write_text(out / "plan.csv", plan.to_csv(index=False))


def _stop_reason(rows, settings, piles: int, cpu: float) -> str:
    if piles >= int(settings.n_initial) + settings.patience * int(settings.batch) and \
            is_stable(rows, settings.stop_rtol, settings.patience, settings.stop_shift):
        return "stable"
    if piles >= int(settings.budget):
        return "budget"
    if settings.cpu_hours is not None and np.isfinite(cpu) and cpu >= float(settings.cpu_hours):
        return "cpu_hours"
    return ""


def _history_dataset(rows: list, settings: FitSettings) -> xr.Dataset:
    it = [r["iteration"] for r in rows]
    par = list(settings.names)
    arr = lambda k: (("iteration", "parameter"), np.array([r[k] for r in rows], float))  # noqa: E731
    return xr.Dataset({"piles": ("iteration", [r["piles"] for r in rows]),
                       "cpu_hours": ("iteration", [r["cpu_hours"] for r in rows], {"units": "h"}),
                       "median": arr("median"), "hdi_low": arr("hdi_low"), "hdi_high": arr("hdi_high"),
                       "hdi_width": arr("hdi_width"), "map": arr("map"),
                       "sampler_converged": ("iteration", [int(r["sampler_converged"]) for r in rows])},
                      coords={"iteration": it, "parameter": par},
                      attrs={"title": "demcal fit: the loop's history, one row per iteration",
                             "hdi_prob": 0.94})
