"""An emulator of the small pile beside the 2000-seed one (issue #38, item 3b): what a multi-fidelity method
runs as its cheap simulator in SBC.  Built from the 2000-seed :class:`~inference.sbc.emulator.PileEmulator` and
the pile-scale study's paired piles at both sizes (the same seven settings, the same number of packings):

    mean_small_q(x) = rho_q * mean_2000_q(x) + a_q + b_q . z(x)

``rho_q`` the level scale (the small piles' mean over the settings over the 2000-seed piles'; heights shrink with
the pile, angles hardly), ``a_q + b_q . z`` (z coded) fitted by weighted least squares to the settings' mean
differences ``mean_small - rho mean_2000`` (their s.e.s from the packings; 7 settings, 4 coefficients, a chi^2
of the remaining 3 d.o.f. says how far a linear discrepancy misses).  Noise: the small piles' own covariance
over the observables (residuals about their setting means, Ledoit-Wolf), independent of the 2000-seed pile's.

Said where it is used: the relation is AR(1) with a linear discrepancy BY CONSTRUCTION (seven one-at-a-time
settings cannot show more), the model a co-kriging assumes, so the emulated pair flatters a multi-fidelity
method by as much as the real piles depart from it (the chi^2); and the pile-scale settings hold the six other
parameters at the PB centre, the lab cases at their measured values: the discrepancy is assumed to carry over.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = ["SmallPileEmulator", "fit_small_pile_emulator"]


@dataclass
class SmallPileEmulator:
    """The cheap pile: ``high`` the 2000-seed emulator, ``rho`` (m,), ``coef`` (m, 1 + k) the linear discrepancy
    (intercept, then per coded parameter), ``cov`` (m, m) its own noise, ``n_seeds`` its size, ``fit`` per
    observable the discrepancy's chi^2 and d.o.f. on the settings."""

    high: object
    rho: np.ndarray
    coef: np.ndarray
    cov: np.ndarray
    n_seeds: int
    fit: dict

    @property
    def names(self):
        return self.high.names

    @property
    def lower(self):
        return self.high.lower

    @property
    def upper(self):
        return self.high.upper

    @property
    def observables(self):
        return self.high.observables

    @property
    def sd(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov))

    def mean(self, X) -> np.ndarray:
        Z = self.high.coded(X)
        return self.rho[None] * self.high.mean(X) + self.coef[:, 0][None] + Z @ self.coef[:, 1:].T

    def sample(self, X, rng: np.random.Generator) -> np.ndarray:
        mu = self.mean(X)
        L = np.linalg.cholesky(self.cov + 1e-12 * np.diag(np.diag(self.cov)))
        return mu + rng.standard_normal(mu.shape) @ L.T

    def describe(self) -> dict:
        return {"n_seeds": int(self.n_seeds), "rho": dict(zip(self.observables, map(float, self.rho))),
                "discrepancy": {q: dict(zip(["intercept", *self.names], map(float, c)))
                                for q, c in zip(self.observables, self.coef)},
                "noise_sd": dict(zip(self.observables, map(float, self.sd))), "fit": self.fit,
                "family": "rho * (2000-seed emulator) + linear discrepancy (WLS on the pile-scale settings) + "
                          "own noise covariance (Ledoit-Wolf)"}


def _setting_stats(piles: pd.DataFrame, n_seeds: int, settings: dict, observables) -> tuple:
    """Per setting (in ``settings``' order): mean, s.e. and the residuals about the mean, of size ``n_seeds``."""
    g = piles[piles.n_seeds == n_seeds]
    means, ses, res = [], [], []
    for s in settings:
        v = g[g.setting == s][list(observables)].to_numpy(float)
        if len(v) < 2:
            raise ValueError(f"setting {s!r} has {len(v)} piles of {n_seeds} seeds: at least 2 are needed")
        means.append(np.nanmean(v, 0))
        ses.append(np.nanstd(v, 0, ddof=1) / np.sqrt(np.isfinite(v).sum(0)))
        res.append(v - np.nanmean(v, 0))
    return np.array(means), np.array(ses), np.vstack(res)


def fit_small_pile_emulator(high, piles: pd.DataFrame, settings: dict, *, n_seeds: int = 1000,
                            reference: int = 2000) -> SmallPileEmulator:
    """Fit :class:`SmallPileEmulator` (module docstring).  ``high`` the 2000-seed emulator; ``piles`` the
    pile-scale study's piles (columns n_seeds, setting and the observables; one rolling model); ``settings``
    ``{setting: {parameter: value}}`` of the piles' settings (natural units)."""
    from scipy.stats import chi2 as chi2_dist
    from sklearn.covariance import LedoitWolf

    obs, names = list(high.observables), list(high.names)
    keys = list(settings)
    m_s, se_s, R = _setting_stats(piles, n_seeds, keys, obs)
    m_r, se_r, _ = _setting_stats(piles, reference, keys, obs)
    X = np.array([[settings[s][n] for n in names] for s in keys], float)
    F = np.column_stack([np.ones(len(keys)), high.coded(X)])
    rho, coef, fit = np.empty(len(obs)), np.empty((len(obs), F.shape[1])), {}
    for j, q in enumerate(obs):
        rho[j] = float(np.mean(m_s[:, j]) / np.mean(m_r[:, j]))
        d = m_s[:, j] - rho[j] * m_r[:, j]
        w = 1.0 / np.clip(se_s[:, j] ** 2 + rho[j] ** 2 * se_r[:, j] ** 2, 1e-300, None)
        coef[j] = np.linalg.lstsq(F * np.sqrt(w)[:, None], d * np.sqrt(w), rcond=None)[0]
        chi2 = float(np.sum(w * (d - F @ coef[j]) ** 2))
        dof = len(keys) - F.shape[1]
        fit[q] = {"chi2": chi2, "dof": int(dof), "p": float(chi2_dist.sf(chi2, dof)) if dof > 0 else float("nan")}
    ok = np.all(np.isfinite(R), axis=1)
    sd = R[ok].std(0, ddof=len(keys))
    C = LedoitWolf(assume_centered=True).fit(R[ok] / sd).covariance_
    dd = np.sqrt(np.diag(C))
    cov = (C / np.outer(dd, dd)) * np.outer(sd, sd)  # sd: residual d.o.f. (piles - settings)
    return SmallPileEmulator(high, rho, coef, cov, int(n_seeds), fit)
