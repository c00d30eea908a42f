"""The likelihood of a lab's observed means given one surrogate per observable, with the observables of one
pile correlated:

    y_bar ~ N(mu(theta), S / n + R o s(theta) s(theta)' + diag(delta_q^2))

* ``y_bar`` (m,): the lab's mean of each observable over its ``n`` piles;
* ``S`` (m, m): the covariance of the observables of ONE pile, ``D R D``: ``D`` the lab's s.d. of one pile
  (from its replicates, or stated), ``R`` their correlation (:func:`pile_correlation`); ``S / n`` is
  ``R_ij sd_i sd_j / sqrt(n_i n_j)``, exact where every pile has every observable.  An s.d. estimated from the
  lab's own n piles is itself uncertain (the mean's error over s / sqrt(n) is Student-t with n - 1 dof, not
  normal): it is widened by :func:`estimated_sd_factor` (n = 6: x 1.23), so that the Gaussian's 90 % interval
  is the t's; a stated s.d. (``--lab-sd``) is taken as known.  Measured (issue #38, SBC on the emulator,
  ``studies/coverage_diagnosis.py``, 40 truths): with the plug-in s.d. of 6 piles the lab residual's squared
  distance at the truth averaged 12.5 (7.1 with the true s.d.) where chi^2_7 gives 7 and t_5 predicts 11.7;
* ``s_q(theta)``: the surrogate's s.d. of its mean response of observable q (the GP's uncertainty); the
  surrogates' errors correlated as the piles they were fitted to (``R o s s'``, ``o`` elementwise): a GP's error
  is mostly its training piles' scatter, which is correlated across observables by ``R``.  Measured (issue #38,
  ``studies/gp_error_at_truth.py``, 40 SBC truths): the GPs' standardised errors at the truth correlate 0.83 -
  0.91 among the three angles and -0.82 - -0.87 with the base radius (``R``: 0.85 - 0.92 and -0.77 - -0.90);
  taken as independent (``surrogate_correlation=False``, the fit before 2026-12-25) three angle GPs seemed to
  average away an error they share;
* ``delta_q``: an optional model-discrepancy bias of observable q, ``N(0, delta_q^2)``, independent across
  observables, marginalised (adds ``delta_q^2``); 0: none.

Two forms (``form``): ``"gaussian"``, the density above, ``-(r' C^-1 r + log det C) / 2``; and
``"implausibility"``, history matching's (Craig et al. 1997, Vernon et al. 2010): the same squared distance
``r' C(theta)^-1 r`` with the log-determinant of the lab's and the discrepancy's covariance only, so that the
surrogates' variance widens the posterior where they are unsure but does not penalise those regions through
``log det C(theta)``.  That penalty is a property of where the piles were put, not of the physics: the loop puts
its piles where the posterior is, the surrogates grow sure there, and a truth where they are less sure loses mass.
Measured (issue #38, ``studies/fit_grid_posterior.py``: the fits' own final GPs, posterior on a grid, 200 SBC
truths): see ``docs/inference.md``.

The simulated piles' own scatter is not added again: the lab's piles are piles, their s.d. is that scatter.
The object has the interface of :class:`inference.virtual.joint.JointGaussianLikelihood` (its components give
each observable's marginal predictive), so :func:`inference.calibration.calibrate_likelihood` samples it.
"""
from __future__ import annotations

import numpy as np

from inference.calibration.likelihood import GaussianLikelihood
from inference.calibration.surrogates import as_surrogate, predict_natural
from inference.virtual.joint import JointGaussianLikelihood

from .observables import OBSERVABLES

__all__ = ["CorrelatedGaussianLikelihood", "pile_correlation", "standardised_residuals", "estimated_sd_factor"]

#: the likelihood's forms (module docstring)
FORMS = ("gaussian", "implausibility")
#: the interval whose Student-t width the widened Gaussian matches (:func:`estimated_sd_factor`)
MATCHED_LEVEL = 0.90


def estimated_sd_factor(n) -> np.ndarray:
    """Per observable, the factor on ``s / sqrt(n)`` (``s`` estimated from ``n`` piles) that makes the Gaussian's
    :data:`MATCHED_LEVEL` interval of the mean the Student-t's with ``n - 1`` dof: ``t_q(n-1) / z_q``
    (n = 2: 3.84, 3: 1.78, 6: 1.23, 20: 1.05, large: 1); 1 where n < 2 (no s.d. estimated)."""
    from scipy.stats import norm, t

    n = np.asarray(n, float)
    q = 0.5 + MATCHED_LEVEL / 2
    nu = np.where(n >= 2, n - 1, 1.0)
    return np.where(n >= 2, t.ppf(q, nu) / norm.ppf(q), 1.0)

_LOG2PI = np.log(2 * np.pi)


def standardised_residuals(values: np.ndarray) -> np.ndarray:
    """Rows of ``values`` (piles, m) that are finite in every column, centred and scaled per column (ddof 1)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v).all(1)]
    if len(v) < 2:
        return np.zeros((0, v.shape[1]))
    r = v - v.mean(0)
    sd = r.std(0, ddof=1)
    sd[sd == 0] = 1.0
    return r / sd


def pile_correlation(*residual_sets) -> tuple[np.ndarray, int]:
    """Correlation of the observables of one pile from standardised residuals (each set (rows, m), e.g. the lab's
    piles about their mean and the simulated piles about their surrogates' means), pooled and shrunk towards
    the identity by Ledoit-Wolf (so it stays positive definite with few piles).  Returns ``(R, rows used)``;
    the identity where fewer than 3 rows are available."""
    from sklearn.covariance import LedoitWolf

    sets = [np.asarray(s, float) for s in residual_sets if s is not None and len(s)]
    m = next((s.shape[1] for s in residual_sets if s is not None), 0)
    if not sets or sum(len(s) for s in sets) < 3 or m < 2:
        return np.eye(m), sum(len(s) for s in sets)
    z = np.vstack(sets)
    c = LedoitWolf(assume_centered=True).fit(z).covariance_
    d = np.sqrt(np.diag(c))
    return c / np.outer(d, d), len(z)


def sd_widening(lab) -> dict:
    """Per observable of ``lab``, the factor on its mean's s.e.: :func:`estimated_sd_factor` of its piles, 1 where
    its s.d. is stated (``lab.stated``)."""
    stated = set(getattr(lab, "stated", ()))
    return {q: 1.0 if q in stated else float(f) for q, f in zip(lab.observables, estimated_sd_factor(lab.n))}


class CorrelatedGaussianLikelihood(JointGaussianLikelihood):
    """See the module docstring.  ``surrogates`` one per observable of ``lab`` (same order), ``correlation`` R,
    ``discrepancy_sds`` one per observable (0: none)."""

    def __init__(self, surrogates, lab, correlation, discrepancy_sds=None, include_surrogate_variance: bool = True,
                 sd_uncertainty: bool = True, surrogate_correlation: bool = True, form: str = "gaussian"):
        if form not in FORMS:
            raise ValueError(f"likelihood form {form!r} is not known: allowed {', '.join(FORMS)}")
        surs = [as_surrogate(s) for s in surrogates]
        m = len(lab.observables)
        if len(surs) != m:
            raise ValueError(f"need one surrogate per observable ({m}), got {len(surs)}")
        disc = np.zeros(m) if discrepancy_sds is None else np.asarray(discrepancy_sds, float)
        R = np.asarray(correlation, float)
        if R.shape != (m, m):
            raise ValueError(f"the correlation must be ({m}, {m}), got {R.shape}")
        widen = np.array(list(sd_widening(lab).values())) if sd_uncertainty else np.ones(m)
        scale = widen * np.asarray(lab.sd, float) / np.sqrt(lab.n.astype(float))
        comps = [GaussianLikelihood(s, float(lab.mean[j]), float(scale[j]) ** 2, 0.0,
                                    include_surrogate_variance, q, OBSERVABLES[q].units, float(disc[j]) ** 2)
                 for j, (s, q) in enumerate(zip(surs, lab.observables))]
        super().__init__(comps)
        self.sd_widening = widen
        self.mean_covariance = R * np.outer(scale, scale)
        self.correlation = R
        self.discrepancy_sds = disc
        self.surrogate_correlation = bool(surrogate_correlation)
        self.observed_vector = np.asarray(lab.mean, float)
        self.form = form
        self.fixed_logdet = float(np.linalg.slogdet(self.mean_covariance + np.diag(disc**2))[1])

    def loglike(self, x):
        quad, logdet = self.loglike_terms(x)
        if self.form == "implausibility":
            logdet = np.full_like(logdet, self.fixed_logdet)
        return -0.5 * (quad + logdet + len(self.components) * _LOG2PI)

    def loglike_terms(self, x) -> tuple[np.ndarray, np.ndarray]:
        """``(r' C^-1 r, log det C)`` at each row of ``x``: the log-likelihood's two parts (the second is where a
        surrogate's uncertainty penalises a region)."""
        x = np.atleast_2d(np.asarray(x, float))
        mu, sd, disc = [], [], []
        for c in self.components:
            m_, s_ = predict_natural(c.surrogate, x)
            mu.append(m_)
            sd.append(s_ if c.include_surrogate_variance else 0.0 * s_)
            disc.append(c.discrepancy_variance)
        mu, sd = np.column_stack(mu), np.column_stack(sd)
        eye = np.eye(len(self.components))
        R = self.correlation if self.surrogate_correlation else eye
        C = self.mean_covariance[None] + R[None] * sd[:, :, None] * sd[:, None, :] + (np.asarray(disc) * eye)[None]
        L = np.linalg.cholesky(C)
        r = (self.observed_vector[None] - mu)[..., None]
        z = np.linalg.solve(L, r)[..., 0]
        logdet = 2 * np.log(np.diagonal(L, axis1=1, axis2=2)).sum(1)
        return (z**2).sum(1), logdet

    def describe(self) -> dict:
        d = super().describe()
        d.update(kind="correlated Gaussian over the observables of one pile",
                 correlation=np.round(self.correlation, 4).tolist(),
                 discrepancy_sds=self.discrepancy_sds.tolist(),
                 surrogate_errors="correlated as the piles (R)" if self.surrogate_correlation else "independent",
                 form=self.form if self.form == "gaussian" else
                 "implausibility (history matching: log det of the lab's and discrepancy's covariance only)",
                 lab_sd_widening=np.round(self.sd_widening, 4).tolist(),
                 lab_sd_widening_rule=f"Student-t {MATCHED_LEVEL:.0%} interval of a mean whose s.d. is estimated "
                                      "from its n piles (stated s.d.s: 1)")
        return d
