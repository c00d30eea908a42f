"""Why does `demcal fit` under-cover in the SBC (issue #38)?  Its likelihood, checked at the truth.

At each SBC truth (the same truths, labs and seeds as ``studies/coverage.py --stage sbc --method fit``), the fit
runs to its end; then at the TRUE parameters theta* the residual of the lab's means about the surrogates,

    r = y_bar - GP(theta*) = (y_bar - mu(theta*)) + (mu(theta*) - GP(theta*))  (lab part + surrogate part),

is compared with the covariance the likelihood states for it: C = R D D / n (lab) + diag(s^2) (surrogate).
If C is honest, r' C^-1 r ~ chi^2_m (m observables) and so is each part under its own block; a part whose
squared distance runs far above m is the overconfident one.  The emulator gives mu(theta*) and the true pile
covariance Sigma exactly (what no DEM study can), so the lab part is also checked against Sigma / n.

    python studies/coverage_diagnosis.py --truths 30 --workers 2     # -> studies/results/coverage/diagnosis/
    python studies/coverage_diagnosis.py --exact-surrogate --truths 40   # the likelihood alone, no GP
    python studies/coverage_diagnosis.py --exact-surrogate --grid --truths 200   # ... and no sampler (~3 min)

Writes ``diagnosis.csv`` (one row per truth) and prints the medians and means against chi^2_m.
``diagnosis.csv`` was made before the two fixes it led to (the library of commit a2bf6d8: the lab's plug-in
s.d. and the GPs' fitted length scales; its ``d2_gp_lengthscale_mixture`` column came from an earlier copy of
the length-scale integration on a grid of x0.35..x1); ``--tag _after`` reruns it on the fixed fit, where
``d2_gp_diag`` is the fit's own GP (length scales integrated, ``surrogate.gp.integrate_length_scales``) and
``d2_gp_plugin`` the same GP with its fitted length scales taken as known.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "studies"))


def _d2(r, C) -> float:
    L = np.linalg.cholesky(C)
    z = np.linalg.solve(L, r)
    return float(z @ z)


def plugin_gp(gp):
    """The fit's GP with its fitted length scales taken as known (its length-scale mixture, if any, dropped)."""
    from surrogate.gp import GPRegression

    return GPRegression(gp.names, gp.lower, gp.upper, gp.x_coded, gp.y, gp.kernel, gp.seed, gp.n_restarts,
                        gp.response, gp.units, gp.gpr)


def diagnose_truth(i: int, out: str, n_lab: int = 6, budget: int = 60, seed: int = 0, quick: bool = True,
                   kernel: str = "quad+matern52", length_scales: str = "integrated") -> dict:
    """One truth: the fit, then the residual at the truth against the stated covariance (see the module)."""
    from coverage import load_emulator
    from inference.fit import FitSettings, lab_from_values, run_fit
    from inference.fit.likelihood import CorrelatedGaussianLikelihood
    from inference.fit.loop import FINAL_SAMPLER, LOOP_SAMPLER, QUICK_SAMPLER
    from inference.sbc.coverage import EmulatedSimulator, _uniform_draw
    from inference.calibration.surrogates import predict_natural
    from surrogate.coding import Factor

    em, _ = load_emulator(ROOT / "studies" / "results" / "coverage")
    rng = np.random.default_rng([int(seed), i])
    truth = _uniform_draw(em.lower, em.upper)(rng)  # as inference.sbc.coverage._one_truth
    lab_sim = EmulatedSimulator(em, seed=10_000_000 + 1000 * int(seed) + i)
    piles = lab_sim.piles(np.repeat(truth[None], n_lab, 0), np.arange(n_lab))
    lab = lab_from_values(dict(zip(em.observables, piles.T)), f"SBC truth {i}", "emulated")
    factors = [Factor(n, lo, hi) for n, lo, hi in zip(em.names, em.lower, em.upper)]
    loop = dict(QUICK_SAMPLER) if quick else dict(LOOP_SAMPLER)
    final = dict(QUICK_SAMPLER, max_steps=3000) if quick else dict(FINAL_SAMPLER)
    st = FitSettings(factors, tuple(lab.observables), budget, batch=4, seed=int(seed) * 100_000 + i,
                     loop_sampler=loop, final_sampler=final, kernel=kernel, length_scales=length_scales)
    sim = EmulatedSimulator(em, seed=int(seed) * 100_000 + i)
    res = run_fit(sim, lab, st, Path(out) / f"truth_{i:04d}", progress=False)
    lik = CorrelatedGaussianLikelihood(res.gps, lab, res.correlation)
    cols = [em.observables.index(q) for q in lab.observables]
    mu = em.mean(truth[None])[0, cols]
    gp = np.array([predict_natural(c.surrogate, truth[None])[0][0] for c in lik.components])
    s = np.array([predict_natural(c.surrogate, truth[None])[1][0] for c in lik.components])
    ybar = np.asarray(lab.mean, float)
    S_lab = lik.mean_covariance
    Sigma = em.cov[np.ix_(cols, cols)]
    r_lab, r_gp = ybar - mu, mu - gp
    plug = [plugin_gp(g).predict(truth[None]) for g in res.gps]  # the fitted length scales, taken as known
    r_plug = mu - np.array([m_[0][0] for m_ in plug])
    s_plug = np.array([m_[1][0] for m_ in plug])
    w_fitted = [dict(zip(g.mixture_factors, (w for w, _ in g.mixture))).get(1.0, 0.0) if g.mixture else 1.0
                for g in res.gps]
    m = len(cols)
    draws = np.asarray(res.calibration.samples, float)
    scale = em.upper - em.lower
    return dict(truth=i, m=m, piles=res.piles, stopped_by=res.stopped_by,
                d2_total=_d2(r_lab + r_gp, S_lab + np.diag(s**2)),
                d2_total_gp_correlated=_d2(r_lab + r_gp, S_lab + np.diag(s) @ res.correlation @ np.diag(s)),
                d2_lab_stated=_d2(r_lab, S_lab), d2_lab_true=_d2(r_lab, Sigma / n_lab),
                d2_gp_diag=_d2(r_gp, np.diag(s**2) + 1e-30 * np.eye(m)),
                d2_gp_plugin=_d2(r_plug, np.diag(s_plug**2) + 1e-30 * np.eye(m)),
                weight_fitted_length=float(np.median(w_fitted)),
                d2_gp_correlated=_d2(r_gp, np.diag(s) @ res.correlation @ np.diag(s) + 1e-30 * np.eye(m)),
                lab_sd_over_true=float(np.median(np.asarray(lab.sd, float) / np.sqrt(np.diag(Sigma)))),
                gp_sd_over_lab_se=float(np.median(s / np.sqrt(np.diag(Sigma) / n_lab))),
                gp_noise_over_true=float(np.median(np.sqrt([g.noise_variance for g in res.gps]) /
                                                   np.sqrt(np.diag(Sigma)))),
                gp_shortest_length=float(np.median([g.length_scales.min() for g in res.gps])),
                **{f"z_{n}": float((np.median(draws[:, k]) - truth[k]) / draws[:, k].std()) for k, n in
                   enumerate(em.names)},
                **{f"sd_{n}": float(draws[:, k].std() / scale[k]) for k, n in enumerate(em.names)})


class ExactSurrogate:
    """Observable ``j`` of the emulator's mean as a surrogate with no error (the surrogate protocol)."""

    input_units = "natural"

    def __init__(self, em, j: int):
        d = em.to_dict()
        self.names, self.lower, self.upper, self.j = tuple(em.names), em.lower, em.upper, j
        self.powers, self.coef, self.intercept = np.array(d["powers"]), np.array(d["coef"])[j], d["intercept"][j]
        self.scatter_variance, self.label = float(em.cov[j, j]), "the emulator's exact mean"

    def mean_sd(self, x):
        z = 2.0 * (np.atleast_2d(x) - self.lower) / (self.upper - self.lower) - 1.0
        m = self.intercept + np.prod(z[:, None, :] ** self.powers[None], axis=2) @ self.coef
        return m, np.zeros(len(m))


def exact_surrogate_truth(i: int, widen: bool, n_lab: int = 6, seed: int = 0, full: bool = False,
                          design: Path | None = None) -> dict:
    """The likelihood alone at SBC truth ``i``: the exact mean as the surrogate (no GP), the true correlation, the
    quick sampler; ``widen`` the lab s.d.'s Student-t widening.  Coverage of the central 90 % interval, z-scores.
    ``design``: a fit's ``plan.csv`` of this truth; then the correlation is estimated as the fit estimates it
    (:func:`inference.fit.likelihood.pile_correlation` of the lab's piles and the design's emulated piles, these
    about the exact mean: the estimate's own error, without the GP's)."""
    from coverage import load_emulator
    from inference.calibration.posterior import calibrate_likelihood
    from inference.fit import lab_from_values
    from inference.fit.likelihood import CorrelatedGaussianLikelihood
    from inference.fit.loop import FINAL_SAMPLER, QUICK_SAMPLER
    from inference.sbc.coverage import EmulatedSimulator, _uniform_draw

    em, _ = load_emulator(ROOT / "studies" / "results" / "coverage")
    truth = _uniform_draw(em.lower, em.upper)(np.random.default_rng([int(seed), i]))
    piles = EmulatedSimulator(em, seed=10_000_000 + 1000 * int(seed) + i).piles(np.repeat(truth[None], n_lab, 0),
                                                                                np.arange(n_lab))
    lab = lab_from_values(dict(zip(em.observables, piles.T)), f"SBC truth {i}", "emulated")
    cols = [em.observables.index(q) for q in lab.observables]
    C = em.cov[np.ix_(cols, cols)]
    R = C / np.sqrt(np.outer(np.diag(C), np.diag(C)))
    if design is not None:
        from inference.fit.likelihood import pile_correlation, standardised_residuals

        plan = pd.read_csv(design)
        X = plan[list(em.names)].to_numpy(float)
        Y = EmulatedSimulator(em, seed=int(seed) * 100_000 + i).piles(X, plan["run"].to_numpy())[:, cols]
        R, _ = pile_correlation(standardised_residuals(piles[:, cols]),
                                standardised_residuals(Y - em.mean(X)[:, cols]))
    lik = CorrelatedGaussianLikelihood([ExactSurrogate(em, j) for j in cols], lab, R, sd_uncertainty=widen)
    sampler = dict(FINAL_SAMPLER) if full else dict(QUICK_SAMPLER, max_steps=3000)
    s = np.asarray(calibrate_likelihood(lik, seed=i, **sampler).samples)
    lo, hi = np.quantile(s, 0.05, 0), np.quantile(s, 0.95, 0)
    return {"truth": i, "lab_sd": "t-widened" if widen else "plug-in", "sampler": "full" if full else "quick",
            "correlation": "true" if design is None else "estimated",
            **{f"in90_{n}": bool(lo[k] <= truth[k] <= hi[k]) for k, n in enumerate(em.names)},
            **{f"z_{n}": float((np.median(s[:, k]) - truth[k]) / s[:, k].std()) for k, n in enumerate(em.names)}}


def exact_surrogate_stage(out: Path, n: int, full: bool = False, estimated: bool = False) -> None:
    """``exact_surrogate.csv``: :func:`exact_surrogate_truth` for truths 0..n-1, plug-in and widened (quick
    sampler); with ``full`` ``exact_surrogate_full.csv``, widened, the final sampler; with ``estimated``
    ``exact_surrogate_estimated_r.csv``, widened, true and estimated correlation (the designs of ``out/work``)."""
    if estimated:
        rows = [exact_surrogate_truth(i, True, full=full, design=d) for i in range(n)
                for d in (None, out / "work" / f"truth_{i:04d}" / "plan.csv")]
        name, by = "exact_surrogate_estimated_r.csv", "correlation"
    else:
        rows = [exact_surrogate_truth(i, w, full=full) for w in ((True,) if full else (False, True))
                for i in range(n)]
        name, by = ("exact_surrogate_full.csv" if full else "exact_surrogate.csv"), "lab_sd"
    df = pd.DataFrame(rows)
    df.to_csv(out / name, index=False)
    print(df.groupby(by)[[c for c in df if c.startswith("in90_")]].mean().round(2).to_string())
    print(df.groupby(by)[[c for c in df if c.startswith("z_")]].std().round(2).to_string())


def exact_grid_stage(out: Path, n: int, points: int = 31, true_sd: bool = False) -> pd.DataFrame:
    """``exact_surrogate_grid.csv``: the likelihood alone (exact surrogate, true correlation, lab s.d. widened) at
    SBC truths 0..n-1 with its posterior on a ``points``^3 grid over the prior box instead of MCMC (no sampler
    error): each parameter's posterior CDF at the truth (uniform over truths if the posterior is calibrated), the
    marginal density at the grid's points integrated by the trapezoid rule.  ``true_sd``: the lab's s.d. stated as
    the emulator's true one (``exact_surrogate_grid_true_sd.csv``): what the s.d.'s estimation costs."""
    from coverage import load_emulator
    from inference.fit import lab_from_values
    from inference.fit.likelihood import CorrelatedGaussianLikelihood
    from inference.sbc.coverage import EmulatedSimulator, _uniform_draw

    em, _ = load_emulator(ROOT / "studies" / "results" / "coverage")
    C = em.cov
    R = C / np.sqrt(np.outer(np.diag(C), np.diag(C)))
    g = [np.linspace(lo, hi, points) for lo, hi in zip(em.lower, em.upper)]
    P = np.array(np.meshgrid(*g, indexing="ij")).reshape(len(g), -1).T
    rows = []
    for i in range(n):
        truth = _uniform_draw(em.lower, em.upper)(np.random.default_rng([0, i]))
        piles = EmulatedSimulator(em, seed=10_000_000 + i).piles(np.repeat(truth[None], 6, 0), np.arange(6))
        lab = lab_from_values(dict(zip(em.observables, piles.T)), f"SBC truth {i}", "emulated")
        if true_sd:
            lab = lab.select(lab.observables, dict(zip(em.observables, np.sqrt(np.diag(C)))))
        lik = CorrelatedGaussianLikelihood([ExactSurrogate(em, j) for j in range(len(em.observables))], lab, R)
        ll = np.concatenate([lik.loglike(P[k:k + 5000]) for k in range(0, len(P), 5000)])
        w = np.exp(ll - ll.max())
        w /= w.sum()
        row = {"truth": i}
        mean = w @ P
        sd = np.sqrt(w @ (P - mean) ** 2)
        for k, name in enumerate(em.names):
            m = np.bincount(np.searchsorted(g[k], P[:, k]), weights=w, minlength=points)  # marginal density
            F = np.concatenate([[0.0], np.cumsum((m[:-1] + m[1:]) / 2)])  # trapezoid: F = 0 at the lower bound
            row[f"cdf_{name}"] = float(np.interp(truth[k], g[k], F / F[-1]))
            row[f"coded_{name}"] = float((truth[k] - em.lower[k]) / (em.upper[k] - em.lower[k]))
            row[f"sd_{name}"] = float(sd[k] / (em.upper[k] - em.lower[k]))  # the posterior's s.d. / range
            row[f"error_{name}"] = float(abs(mean[k] - truth[k]) / (em.upper[k] - em.lower[k]))  # its mean's
        rows.append(row)
    df = pd.DataFrame(rows)
    df.to_csv(out / ("exact_surrogate_grid_true_sd.csv" if true_sd else "exact_surrogate_grid.csv"), index=False)
    cdf = df[[f"cdf_{n_}" for n_ in em.names]].to_numpy()
    print(f"{n} truths, grid posterior: central 90 % covers", ((cdf > 0.05) & (cdf < 0.95)).mean(0).round(2),
          "50 %", ((cdf > 0.25) & (cdf < 0.75)).mean(0).round(2))
    return df


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--truths", type=int, default=30)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--full-sampler", action="store_true", help="the fit's own samplers, not the quick ones")
    ap.add_argument("--kernel", default="quad+matern52", help="the fit's GP kernel (surrogate.gp)")
    from surrogate.gp import HYPERPARAMETERS

    ap.add_argument("--gp-hyperparameters", default="integrated", choices=HYPERPARAMETERS,
                    help="the fit's GP hyper-parameters (inference.fit.FitSettings.length_scales)")
    ap.add_argument("--tag", default="", help="appended to the table's name (diagnosis<tag>.csv), e.g. _after")
    ap.add_argument("--out", type=Path, default=ROOT / "studies" / "results" / "coverage" / "diagnosis")
    ap.add_argument("--grid", action="store_true",
                    help="with --exact-surrogate: the posterior on a grid, no sampler (exact_surrogate_grid.csv)")
    ap.add_argument("--true-lab-sd", action="store_true",
                    help="with --grid: the lab's s.d. stated as the emulator's true one")
    ap.add_argument("--estimated-correlation", action="store_true",
                    help="with --exact-surrogate: the correlation estimated as the fit does, beside the true one")
    ap.add_argument("--exact-surrogate", action="store_true",
                    help="the likelihood alone: the emulator's exact mean as the surrogate (exact_surrogate.csv)")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    if a.exact_surrogate and a.grid:
        exact_grid_stage(a.out, a.truths, true_sd=a.true_lab_sd)
        return 0
    if a.exact_surrogate:
        exact_surrogate_stage(a.out, a.truths, full=a.full_sampler, estimated=a.estimated_correlation)
        return 0
    tag = ("_full" if a.full_sampler else "") + \
        ("" if a.kernel == "quad+matern52" else "_" + a.kernel.replace("+", "_")) + \
        ("" if a.gp_hyperparameters == "integrated" else "_" + a.gp_hyperparameters) + a.tag
    path = a.out / f"diagnosis{tag}.csv"
    have = pd.read_csv(path) if path.exists() else pd.DataFrame({"truth": []})
    todo = [i for i in range(a.truths) if i not in set(have["truth"].astype(int))]
    rows = [r for r in have.to_dict("records")]
    if a.workers > 1:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(a.workers) as ex:
            futs = [ex.submit(diagnose_truth, i, str(a.out / f"work{tag}"), quick=not a.full_sampler,
                              kernel=a.kernel, length_scales=a.gp_hyperparameters) for i in todo]
            for f in as_completed(futs):
                rows.append(f.result())
                pd.DataFrame(rows).sort_values("truth").to_csv(path, index=False)
                print(f"{len(rows)}/{a.truths}", flush=True)
    else:
        for i in todo:
            rows.append(diagnose_truth(i, str(a.out / f"work{tag}"), quick=not a.full_sampler, kernel=a.kernel,
                                       length_scales=a.gp_hyperparameters))
            pd.DataFrame(rows).sort_values("truth").to_csv(path, index=False)
    df = pd.DataFrame(rows)
    m = int(df["m"].iloc[0])
    cols = [c for c in df if c.startswith("d2_")]
    print(f"squared distances at the truth (chi^2_{m}: mean {m}, median {m - 2 / 3:.2f}) over {len(df)} truths")
    print(df[cols].agg(["mean", "median"]).T.to_string())
    print(df[[c for c in df if c.startswith(("z_", "sd_")) or c.startswith("gp_") or c.endswith("_over_true")]]
          .agg(["mean", "std", "median"]).T.to_string())
    return 0


if __name__ == "__main__":
    sys.exit(main())
