"""Multi-fidelity calibration (issue #38, item 3b): ``demcal fit``'s loop with small piles beside the 2000-seed
ones, one AR(1) co-kriging per observable (:mod:`surrogate.cokriging`) and the fidelity of each batch chosen by
expected information per CPU second.

The loop (natural units; ``k`` parameters):
1. Start: a Latin hypercube of ``n_small`` small piles; ``n_high`` (>= k + 2) of its points, spread by a greedy
   maximin, also get a 2000-seed pile (nested, as co-kriging wants).
2. Each iteration: co-kriging per observable, the correlated likelihood of ``demcal fit``
   (:class:`inference.fit.likelihood.CorrelatedGaussianLikelihood`, the correlation from the lab's and the
   2000-seed piles' residuals), emcee.  Points: ``demcal fit``'s acquisition (:func:`inference.fit.loop.next_batch`)
   on the small piles' GPs.  Fidelity: over posterior draws, the share of each observable's predictive variance
   that a pile can remove, ``rho^2 var_small`` for a small pile and all of it for a 2000-seed pile (which also
   gets its small twin), relative to the likelihood's variance there; summed over the observables and divided
   by the pile's CPU seconds.  The larger wins; a small batch is ``small_batch`` piles, a 2000-seed one ``batch``.
3. Stop: ``demcal fit``'s stability rule on the HDIs, or the CPU budget (``budget`` 2000-seed piles' worth).

The piles come from emulators in SBC (:class:`~inference.sbc.emulator.PileEmulator` and
:class:`~inference.sbc.two_fidelity.SmallPileEmulator`); the CPU seconds per pile are the DEM's.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .coverage import MethodResult

__all__ = ["multifidelity_method", "choose_fidelity", "MultiFidelityRun"]


def _maximin(X_coded: np.ndarray, n: int) -> np.ndarray:
    """Indices of ``n`` rows of ``X_coded`` spread by greedy maximin (the first: nearest the centre)."""
    idx = [int(np.argmin((X_coded**2).sum(1)))]
    while len(idx) < n:
        d = np.min(((X_coded[:, None, :] - X_coded[idx][None]) ** 2).sum(-1), axis=1)
        d[idx] = -1.0
        idx.append(int(np.argmax(d)))
    return np.array(idx)


def choose_fidelity(cks, lik, draws: np.ndarray, cost_small: float, cost_high: float) -> tuple[str, dict]:
    """``("small" | "high", {"small": value per CPU s, "high": ...})``: module docstring, step 2."""
    v_small = v_high = 0.0
    for ck, comp in zip(cks, lik.components):
        a, d = ck.level_variances(draws)
        base = comp.observation_variance + comp.discrepancy_variance
        v_small += float(np.mean(a / (base + a + d)))
        v_high += float(np.mean((a + d) / (base + a + d)))
    per = {"small": v_small / cost_small, "high": v_high / (cost_high + cost_small)}
    return ("small" if per["small"] > per["high"] else "high"), per


@dataclass
class MultiFidelityRun:
    """The state of one calibration: the piles at each fidelity (natural X, observables Y) and the history."""

    X_small: np.ndarray
    Y_small: np.ndarray
    X_high: np.ndarray
    Y_high: np.ndarray
    rows: list = field(default_factory=list)

    def cpu_seconds(self, cost_small: float, cost_high: float) -> float:
        return len(self.X_small) * cost_small + len(self.X_high) * cost_high


def _fit_cokrigings(run: MultiFidelityRun, settings, it: int, final: bool = False):
    from surrogate.cokriging import fit_cokriging

    from ..fit.observables import OBSERVABLES

    return [fit_cokriging(run.X_small, run.Y_small[:, j], run.X_high, run.Y_high[:, j], settings.lower,
                          settings.upper, settings.names, kernel=settings.kernel, seed=int(settings.seed) + it,
                          response=q, units=OBSERVABLES[q].units,
                          length_scales="integrated" if settings.length_scales == "sampled" and not final
                          else settings.length_scales)
            for j, q in enumerate(settings.observables)]


def _posterior(run, lab, settings, it: int, sampler: dict, seed: int, final: bool = False):
    from inference.calibration.posterior import calibrate_likelihood

    from ..fit.likelihood import CorrelatedGaussianLikelihood, pile_correlation, standardised_residuals

    cks = _fit_cokrigings(run, settings, it, final)
    res_high = standardised_residuals(np.column_stack([run.Y_high[:, j] - ck.mean_sd(run.X_high)[0]
                                                       for j, ck in enumerate(cks)]))
    lab_res = standardised_residuals(lab.values) if lab.values is not None and len(lab.values) >= 3 else None
    R, _ = pile_correlation(lab_res, res_high)
    lik = CorrelatedGaussianLikelihood(cks, lab, R, surrogate_correlation=settings.surrogate_errors == "correlated",
                                       form=settings.likelihood)
    cal = calibrate_likelihood(lik, priors=dict(settings.priors), seed=seed, created_by="inference.sbc.multifidelity",
                               **sampler)
    return cal, cks


def multifidelity_method(small, *, batch: int = 4, small_batch: int = 8, n_small: int = 12, n_high: int = 6,
                         cost_small: float, cost_high: float, loop_sampler: dict | None = None,
                         final_sampler: dict | None = None, kernel: str = "quad+matern52", max_iterations: int = 40,
                         length_scales: str = "integrated", surrogate_errors: str = "correlated",
                         likelihood: str = "gaussian"):
    """The method of the module docstring as an SBC method ``method(emulator, lab, budget, seed, workdir)``:
    ``small`` the small-pile emulator (:class:`~inference.sbc.two_fidelity.SmallPileEmulator`), the costs in CPU
    seconds per pile; ``budget`` counts 2000-seed piles' CPU (``budget * cost_high`` seconds)."""
    from inference.fit import FitSettings
    from inference.fit.loop import FINAL_SAMPLER, LOOP_SAMPLER, is_stable, next_batch, start_design, summarise
    from surrogate.coding import Factor, code

    if not 0 < cost_small < cost_high:
        raise ValueError(f"cost_small {cost_small} is out of range: allowed 0 < cost_small < cost_high {cost_high}")

    def method(emulator, lab, budget: int, seed: int, workdir: Path) -> MethodResult:
        factors = [Factor(n, lo, hi) for n, lo, hi in zip(emulator.names, emulator.lower, emulator.upper)]
        k = len(factors)
        if n_high < k + 2 or n_small < n_high:
            raise ValueError(f"start design {n_small} small / {n_high} high is out of range: allowed "
                             f"n_high >= {k + 2} and n_small >= n_high")
        st = FitSettings(factors, tuple(lab.observables), int(budget), batch=int(batch), n_initial=int(n_small),
                         seed=int(seed), kernel=kernel, loop_sampler=dict(loop_sampler or LOOP_SAMPLER),
                         final_sampler=dict(final_sampler or FINAL_SAMPLER), length_scales=length_scales,
                         surrogate_errors=surrogate_errors, likelihood=likelihood)
        cols = [emulator.observables.index(q) for q in lab.observables]
        spent = {"small": 0, "high": 0}

        def pile(kind, X):
            em = small if kind == "small" else emulator
            out = np.array([em.sample(x[None], np.random.default_rng([int(seed), kind == "high", spent[kind] + i]))[0]
                            for i, x in enumerate(np.atleast_2d(X))])
            spent[kind] += len(out)
            return out[:, cols]

        X0 = start_design(st)
        Xh = X0[_maximin(code(X0, st.lower, st.upper), int(n_high))]
        run = MultiFidelityRun(X0, pile("small", X0), Xh, pile("high", Xh))
        limit = float(budget) * cost_high
        trace, stopped_by = [], "budget"
        for it in range(int(max_iterations)):
            cal, cks = _posterior(run, lab, st, it, st.loop_sampler, int(seed) + 1000 + it)
            cpu = run.cpu_seconds(cost_small, cost_high)
            run.rows.append(summarise(cal, it, len(run.X_high), cpu / 3600.0, 0.0))
            trace.append((cpu / cost_high, np.median(cal.samples, 0)))
            if len(run.rows) > st.patience and is_stable(run.rows, st.stop_rtol, st.patience, st.stop_shift):
                stopped_by = "stable"
                break
            draws = cal.samples[np.random.default_rng([int(seed), 5, it]).choice(len(cal.samples), 300)]
            kind, _ = choose_fidelity(cks, cal.likelihood, draws, cost_small, cost_high)
            each = cost_small if kind == "small" else cost_small + cost_high
            b = min(int(small_batch if kind == "small" else batch), int((limit - cpu) // each))
            if b < 1:
                break
            X = next_batch(cal, [ck.low for ck in cks], st, it, b)
            Ys = pile("small", X)
            run.X_small, run.Y_small = np.vstack([run.X_small, X]), np.vstack([run.Y_small, Ys])
            if kind == "high":
                run.X_high, run.Y_high = np.vstack([run.X_high, X]), np.vstack([run.Y_high, pile("high", X)])
        else:
            stopped_by = "iterations"
        cal, _ = _posterior(run, lab, st, len(run.rows), st.final_sampler, int(seed) + 5000, final=True)
        draws = np.asarray(cal.samples, float)
        cpu = run.cpu_seconds(cost_small, cost_high)
        return MethodResult(draws, np.median(draws, 0), len(run.X_high), cpu / 3600.0, trace,
                            notes=f"stopped by {stopped_by}; {len(run.X_high)} 2000-seed and {len(run.X_small)} "
                                  f"small piles")

    return method
