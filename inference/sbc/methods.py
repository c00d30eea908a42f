"""The calibration methods that SBC compares (issue #38, item 3), each ``method(emulator, lab, budget, seed,
workdir) -> MethodResult`` (:mod:`inference.sbc.coverage`), driving the emulator as its simulator.

:data:`METHODS` maps a name to a factory of such a method (its options as keywords):
- ``"fit"``: ``demcal fit``'s loop (:func:`inference.fit.loop.run_fit`), single fidelity, its posterior draws.
- ``"grainlearning"``: GrainLearning 2's iterative Bayesian filter (``BayesianCalibration`` with a Python
  callback that runs the simulator), its own code, not re-implemented.  GrainLearning 2.0.5 pins numpy < 2,
  which this project's stack cannot take; it runs unchanged on numpy 2 installed without its pins:
  ``pip install --no-deps grainlearning==2.0.5`` (:data:`GRAINLEARNING_INSTALL`; it needs only numpy, scipy,
  scikit-learn and matplotlib, all here).  Its posterior is its last iteration's weighted ensemble
  (importance weights of its SMC at the sigma that meets its effective-sample-size target), resampled.
- ``"acces"``: ACCES (coexist's CMA-ES) through its user script; its spread is a search spread, scored as such.
- ``"classical"``: the paper's procedure (:mod:`inference.sbc.classical`), solution-set ranges as intervals.
- ``"multifidelity"``: small piles beside the 2000-seed ones, AR(1) co-kriging (:mod:`inference.sbc.multifidelity`;
  its first argument the small-pile emulator, :mod:`inference.sbc.two_fidelity`).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .coverage import EmulatedSimulator, MethodResult

__all__ = ["METHODS", "fit_method", "grainlearning_method", "GRAINLEARNING_INSTALL"]

GRAINLEARNING_INSTALL = "pip install --no-deps grainlearning==2.0.5"


def fit_method(*, batch: int = 4, loop_sampler: dict | None = None, final_sampler: dict | None = None,
               cpu_seconds_per_pile: float = 0.0, kernel: str = "quad+matern52", length_scales: str = "integrated",
               surrogate_errors: str = "correlated", likelihood: str = "gaussian"):
    """``demcal fit`` (its loop, stopping rule and final posterior) with ``batch`` piles per iteration, its GPs'
    ``kernel``, ``length_scales`` (hyper-parameters), ``surrogate_errors`` and ``likelihood`` (its form)
    (:class:`inference.fit.FitSettings`)."""
    from inference.fit import FitSettings, run_fit
    from inference.fit.loop import FINAL_SAMPLER, LOOP_SAMPLER
    from surrogate.coding import Factor

    def method(emulator, lab, budget: int, seed: int, workdir: Path) -> MethodResult:
        factors = [Factor(n, lo, hi) for n, lo, hi in zip(emulator.names, emulator.lower, emulator.upper)]
        st = FitSettings(factors, tuple(lab.observables), int(budget), batch=batch, seed=int(seed), kernel=kernel,
                         loop_sampler=dict(loop_sampler or LOOP_SAMPLER),
                         final_sampler=dict(final_sampler or FINAL_SAMPLER), length_scales=length_scales,
                         surrogate_errors=surrogate_errors, likelihood=likelihood)
        sim = EmulatedSimulator(emulator, seed=int(seed), cpu_seconds_per_pile=cpu_seconds_per_pile)
        res = run_fit(sim, lab, st, workdir, progress=False)
        draws = np.asarray(res.calibration.samples, float)
        h = res.history
        trace = [(int(p), np.asarray(m, float)) for p, m in zip(h["piles"].values, h["median"].values)]
        return MethodResult(draws, np.median(draws, 0), res.piles, res.cpu_hours, trace,
                            notes=f"stopped by {res.stopped_by}")

    return method


def _grainlearning():
    try:
        import grainlearning  # noqa: F401
    except ImportError:
        raise RuntimeError(f"GrainLearning is not installed: {GRAINLEARNING_INSTALL} (it pins numpy < 2 but runs "
                           "on numpy 2; see inference.sbc.methods)") from None
    from grainlearning import BayesianCalibration
    from grainlearning.dynamic_systems import DynamicSystem

    return BayesianCalibration, DynamicSystem


def grainlearning_method(*, num_samples: int = 16, num_iter: int = 5, ess_target: float = 0.3,
                         max_num_components: int = 2, n_draws: int = 4000, cpu_seconds_per_pile: float = 0.0,
                         simulator=None):
    """GrainLearning 2 at ``num_samples`` per iteration for ``num_iter`` iterations (its tutorials: about 16 x 5
    for 3 parameters); the budget passed by SBC caps the iterations (``num_iter`` <= budget // num_samples).
    The observables are weighted by their lab relative variance (``inv_obs_weight`` = (s.d. / mean)^2), as a
    careful user with replicates would; GrainLearning scales its covariance with the observations.
    ``simulator(seed)``: the piles in place of the emulator's, an object with ``piles(X, run_ids)`` (one row per
    pile, the emulator's observables) and optionally ``cpu_hours`` (then the CPU reported): e.g.
    :class:`inference.sbc.dem.CampaignPiles`, the DEM in the loop.  A pile with an unmeasured observable (NaN: a
    DEM pile too flat to measure) is given an observation 1000 lab scales away there, i.e. no weight, and
    counted in the notes (GrainLearning itself takes no NaN)."""

    def method(emulator, lab, budget: int, seed: int, workdir: Path) -> MethodResult:
        import os

        BayesianCalibration, DynamicSystem = _grainlearning()
        iters = max(1, min(int(num_iter), int(budget) // int(num_samples)))
        sim = simulator(int(seed)) if simulator is not None else \
            EmulatedSimulator(emulator, seed=int(seed), cpu_seconds_per_pile=cpu_seconds_per_pile)
        cols = [emulator.observables.index(q) for q in lab.observables]
        spent, trace, unmeasured = [0], [], [0]
        mean = np.asarray(lab.mean, float)
        far = mean + 1e3 * np.maximum(np.abs(mean), np.nan_to_num(np.asarray(lab.sd, float)))

        def callback(calib):
            X = np.asarray(calib.system.param_data, float)
            Y = sim.piles(X, spent[0] + np.arange(len(X)))[:, cols]
            spent[0] += len(X)
            bad = ~np.isfinite(Y)  # a DEM pile too flat to measure: GrainLearning takes no NaN, so no match
            unmeasured[0] += int(bad.any(1).sum())
            calib.system.set_sim_data(np.where(bad, far[None], Y)[:, :, None])

        weight = (np.asarray(lab.sd, float) / np.abs(np.asarray(lab.mean, float))) ** 2
        calib = BayesianCalibration.from_dict({
            "num_iter": iters, "callback": callback, "save_fig": -1,
            "system": {"system_type": DynamicSystem, "param_names": list(emulator.names),
                       "param_min": list(map(float, emulator.lower)), "param_max": list(map(float, emulator.upper)),
                       "num_samples": int(num_samples), "obs_data": np.asarray(lab.mean, float)[:, None],
                       "obs_names": list(lab.observables), "inv_obs_weight": list(weight),
                       "sim_name": f"sbc{seed}"},
            "inference": {"Bayes_filter": {"ess_target": float(ess_target)},
                          "sampling": {"max_num_components": int(max_num_components), "covariance_type": "full",
                                       "random_state": int(seed) % (2**31)}},
        })
        cwd = os.getcwd()
        Path(workdir).mkdir(parents=True, exist_ok=True)
        os.chdir(workdir)  # GrainLearning writes its tables and backups relative to the working folder
        try:
            with _quiet():
                for _ in range(iters):
                    stop = calib.run_one_iteration()
                    post = np.asarray(calib.inference.Bayes_filter.get_posterior_at_time(-1), float)
                    X = np.asarray(calib.system.param_data, float)
                    trace.append((spent[0], post @ X))
                    if stop:
                        break
        finally:
            os.chdir(cwd)
        rng = np.random.default_rng(int(seed))
        draws = X[rng.choice(len(X), int(n_draws), p=post / post.sum())]
        cpu = getattr(sim, "cpu_hours", None)
        cpu = spent[0] * cpu_seconds_per_pile / 3600.0 if cpu is None else float(cpu)
        miss = f"; {unmeasured[0]} pile(s) with an unmeasured observable given no weight" if unmeasured[0] else ""
        return MethodResult(draws, post @ X, spent[0], cpu, trace,
                            notes=f"GrainLearning {len(trace)} iterations x {num_samples} samples{miss}")

    return method


class _quiet:
    """Silence GrainLearning's prints (one block per iteration)."""

    def __enter__(self):
        import contextlib
        import io

        self._cm = contextlib.redirect_stdout(io.StringIO())
        self._cm.__enter__()

    def __exit__(self, *exc):
        return self._cm.__exit__(*exc)


METHODS = {"fit": fit_method, "grainlearning": grainlearning_method}


#: the ACCES user script (coexist's format): the parameters block, then one emulated pile and its error
_ACCES_SCRIPT = '''# ACCESS PARAMETERS START
import coexist

parameters = coexist.create_parameters(variables={names!r}, minimums={lower!r}, maximums={upper!r})
access_id = 0
# ACCESS PARAMETERS END
import json

import numpy as np

em = json.load(open({emulator!r}))
lab = json.load(open({lab!r}))
x = np.array([parameters.at[n, "value"] for n in em["names"]], float)
z = 2.0 * (x - np.array(em["lower"])) / (np.array(em["upper"]) - np.array(em["lower"])) - 1.0
f = np.prod(z[None, :] ** np.array(em["powers"]), axis=1)
mu = np.array(em["intercept"]) + np.array(em["coef"]) @ f
cov = np.array(em["cov"])
L = np.linalg.cholesky(cov + 1e-12 * np.diag(np.diag(cov)))
y = mu + L @ np.random.default_rng([{seed}, int(access_id)]).standard_normal(len(mu))
cols = [em["observables"].index(q) for q in lab["observables"]]
error = float(np.sum(((y[cols] - np.array(lab["mean"])) / np.array(lab["se"])) ** 2))
'''


def acces_method(*, num_solutions: int = 8, target_sigma: float = 0.1, cpu_seconds_per_pile: float = 0.0):
    """ACCES (``coexist.Access``, CMA-ES) on the emulator through its own user-script mechanism (one process per
    pile), the error the sum of squared standardised residuals of the lab means (lab s.e. = s.d. / sqrt(n)),
    stopped at its ``target_sigma`` or when the next epoch would pass the budget.  Its spread is a search spread,
    not a posterior: the intervals reported are the final CMA-ES mean +- z x its per-parameter standard deviation,
    and there are no ranks."""

    def method(emulator, lab, budget: int, seed: int, workdir: Path) -> MethodResult:
        import json
        from scipy.stats import norm

        import coexist

        class BudgetAccess(coexist.Access):
            def finished(self, es):  # ACCES's own targets, or the budget spent
                return super().finished(es) or es.countevals + self.setup.population > int(budget)

        work = Path(workdir).resolve()
        work.mkdir(parents=True, exist_ok=True)
        (work / "emulator.json").write_text(json.dumps(emulator.to_dict()))
        se = np.asarray(lab.sd, float) / np.sqrt(np.asarray(lab.n, float))
        (work / "lab.json").write_text(json.dumps({"observables": list(lab.observables),
                                                   "mean": list(map(float, lab.mean)), "se": list(map(float, se))}))
        script = work / "pile.py"
        script.write_text(_ACCES_SCRIPT.format(names=list(emulator.names), lower=list(map(float, emulator.lower)),
                                               upper=list(map(float, emulator.upper)),
                                               emulator=str(work / "emulator.json"), lab=str(work / "lab.json"),
                                               seed=int(seed)))
        cwd = os.getcwd()
        os.chdir(work)  # ACCES writes its folder access_<seed> here
        try:
            with _quiet():
                data = BudgetAccess(str(script)).learn(num_solutions=int(num_solutions), target_sigma=target_sigma,
                                                       random_seed=int(seed) % (2**31), verbose=0)
        finally:
            os.chdir(cwd)
        ep = data.epochs
        names = list(emulator.names)
        mean = np.array([ep[f"{n}_mean"].iloc[-1] for n in names], float)
        std = np.array([ep[f"{n}_std"].iloc[-1] for n in names], float)
        piles = int(len(data.results))
        trace = [(int((i + 1) * num_solutions), np.array([ep[f"{n}_mean"].iloc[i] for n in names], float))
                 for i in range(len(ep))]
        interval = {lv: (mean - norm.ppf(0.5 + lv / 2) * std, mean + norm.ppf(0.5 + lv / 2) * std)
                    for lv in (0.5, 0.9, 0.94)}
        return MethodResult(None, mean, piles, piles * cpu_seconds_per_pile / 3600.0, trace, interval=interval,
                            hdi94=interval[0.94], notes="ACCES: CMA-ES search spread, not a posterior")

    return method


METHODS["acces"] = acces_method


def _classical(**kw):
    from .classical import classical_method

    return classical_method(**kw)


METHODS["classical"] = _classical


def _multifidelity(small, **kw):
    from .multifidelity import multifidelity_method

    return multifidelity_method(small, **kw)


METHODS["multifidelity"] = _multifidelity
