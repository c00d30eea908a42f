"""The fit's own final GPs, posterior on a grid: where does `demcal fit` lose coverage (issue #38)?

``studies/coverage_diagnosis.py --exact-surrogate --grid`` showed the likelihood alone honest (90 %: 0.84 / 0.94 /
0.88 over 200 truths).  Here each SBC truth of a fit store (``--store``, e.g. ``fit_quick_refit_corr``) gets its
fit's final GPs back (the fit's own design ``truth_<i>/plan.csv``, its seeded emulator piles, the GPs and the
likelihood refitted as :func:`inference.fit.loop.fit_likelihood` fits them at the fit's last iteration) and the
posterior on a ``--points``^3 grid over the prior box, with no sampler.  Each parameter's posterior CDF at the truth
is compared with the exact-surrogate grid's (the ideal) and with the fit's own (its rank in the SBC store).

Variants on the same GPs (diagnostic, not proposals): ``fit`` (the likelihood as it is), ``flat_logdet`` (the same
quadratic form, the log-determinant held at the lab's: is it the surrogates' variance penalising regions, through
``log det C(theta)``, that moves the posterior?), ``means_only`` (the surrogates' variance left out).

    python studies/fit_grid_posterior.py --store fit_quick_refit_corr --truths 200   # ~10 s of one core per truth

Writes ``studies/results/coverage/diagnosis/fit_grid_<store>.csv`` (one row per truth and variant; resumable).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "studies"))
COVERAGE = ROOT / "studies" / "results" / "coverage"


def grid(em, points: int):
    g = [np.linspace(lo, hi, points) for lo, hi in zip(em.lower, em.upper)]
    return g, np.array(np.meshgrid(*g, indexing="ij")).reshape(len(g), -1).T


def cdf_at(P, g, w, truth) -> np.ndarray:
    """Each parameter's marginal posterior CDF at the truth (weights ``w`` on the grid ``P``; trapezoid rule)."""
    out = []
    for k in range(P.shape[1]):
        m = np.bincount(np.searchsorted(g[k], P[:, k]), weights=w, minlength=len(g[k]))
        F = np.concatenate([[0.0], np.cumsum((m[:-1] + m[1:]) / 2)])
        out.append(float(np.interp(truth[k], g[k], F / F[-1])))
    return np.array(out)


def refit(i: int, store: str, seed: int = 0, n_lab: int = 6):
    """``(em, truth, lik, X)``: truth ``i`` of ``store`` with its fit's final likelihood refitted."""
    from coverage import load_emulator
    from inference.fit import FitSettings, lab_from_values
    from inference.fit.loop import fit_likelihood
    from inference.sbc.coverage import EmulatedSimulator, _uniform_draw
    from surrogate.coding import Factor

    em, _ = load_emulator(COVERAGE)
    work = COVERAGE / store / f"truth_{i:04d}"
    truth = _uniform_draw(em.lower, em.upper)(np.random.default_rng([int(seed), i]))
    piles = EmulatedSimulator(em, seed=10_000_000 + 1000 * int(seed) + i).piles(np.repeat(truth[None], n_lab, 0),
                                                                                np.arange(n_lab))
    lab = lab_from_values(dict(zip(em.observables, piles.T)), f"SBC truth {i}", "emulated")
    ident = json.loads((work / "settings.json").read_text())
    st = FitSettings([Factor(*f) for f in ident["factors"]], tuple(ident["observables"]), 10**6,
                     batch=ident["batch"], n_initial=ident["n_initial"], seed=ident["seed"], kernel=ident["kernel"],
                     length_scales=ident["length_scales"])
    lab = lab.select(list(st.observables))
    plan = pd.read_csv(work / "plan.csv")
    X = plan[list(st.names)].to_numpy(float)
    Y = EmulatedSimulator(em, seed=int(seed) * 100_000 + i).piles(X, plan["run"].to_numpy())
    Y = Y[:, [em.observables.index(q) for q in st.observables]]
    it = len(json.loads((work / "history.json").read_text()))
    lik, _, _ = fit_likelihood(X, Y, lab, st, it, final=True)
    return em, truth, lik, X


def one_truth(i: int, store: str, points: int = 21) -> list[dict]:
    em, truth, lik, X = refit(i, store)
    g, P = grid(em, points)
    quad, logdet = map(np.concatenate, zip(*[lik.loglike_terms(P[k:k + 4000]) for k in range(0, len(P), 4000)]))
    for c in lik.components:  # the same likelihood without the surrogates' variance
        c.include_surrogate_variance = False
    quad0 = np.concatenate([lik.loglike_terms(P[k:k + 4000])[0] for k in range(0, len(P), 4000)])
    for c in lik.components:
        c.include_surrogate_variance = True
    lls = {"fit": -0.5 * (quad + logdet), "flat_logdet": -0.5 * (quad + lik.fixed_logdet), "means_only": -0.5 * quad0}
    t_quad, t_logdet = (float(v[0]) for v in lik.loglike_terms(truth[None]))
    rows = []
    for name, ll in lls.items():
        w = np.exp(ll - ll.max())
        w /= w.sum()
        mean = w @ P
        sd = np.sqrt(w @ (P - mean) ** 2)
        m_quad, m_logdet = (float(v[0]) for v in lik.loglike_terms(mean[None]))
        rows.append({"truth": i, "variant": name, **{f"cdf_{n}": c for n, c in zip(em.names, cdf_at(P, g, w, truth))},
                     **{f"coded_{n}": float((truth[k] - em.lower[k]) / (em.upper[k] - em.lower[k]))
                        for k, n in enumerate(em.names)},
                     **{f"sd_{n}": float(sd[k] / (em.upper[k] - em.lower[k])) for k, n in enumerate(em.names)},
                     **{f"error_{n}": float(abs(mean[k] - truth[k]) / (em.upper[k] - em.lower[k]))
                        for k, n in enumerate(em.names)},
                     "quad_truth_minus_mean": t_quad - m_quad, "logdet_truth_minus_mean": t_logdet - m_logdet,
                     "piles_near": int((np.abs((X - truth) / (em.upper - em.lower)).max(1) < 0.15).sum())})
    return rows


def summary(df: pd.DataFrame, names) -> str:
    ideal = pd.read_csv(COVERAGE / "diagnosis" / "exact_surrogate_grid.csv").set_index("truth")
    lines = [f"{df['truth'].nunique()} truths; central 90 % cover (outer fifths of each parameter's range)"]
    for v, d in [("ideal (exact surrogate)", ideal.loc[sorted(df["truth"].unique())].reset_index())] + \
            list(df.groupby("variant")):
        cells = []
        for n in names:
            c = d[f"cdf_{n}"].to_numpy()
            inside = (c > 0.05) & (c < 0.95)
            fifth = np.clip((d[f"coded_{n}"].to_numpy() * 5).astype(int), 0, 4)
            cells.append(f"{n} {inside.mean():.2f} ({inside[fifth == 0].mean():.2f}, {inside[fifth == 4].mean():.2f})")
        lines.append(f"  {v:24s} " + "; ".join(cells))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", default="fit_quick_refit_corr", help="a fit's SBC folder under studies/results/coverage")
    ap.add_argument("--truths", type=int, default=200)
    ap.add_argument("--points", type=int, default=21)
    a = ap.parse_args(argv)
    path = COVERAGE / "diagnosis" / f"fit_grid_{a.store}.csv"
    have = pd.read_csv(path) if path.exists() else pd.DataFrame({"truth": []})
    rows = have.to_dict("records")
    for i in range(a.truths):
        if i in set(have["truth"].astype(int)) or not (COVERAGE / a.store / f"truth_{i:04d}" / "plan.csv").exists():
            continue
        rows += one_truth(i, a.store, a.points)
        tmp = path.with_suffix(".tmp.csv")
        pd.DataFrame(rows).to_csv(tmp, index=False)
        tmp.replace(path)
        print(f"truth {i} done", flush=True)
    df = pd.DataFrame(rows)
    names = [c[4:] for c in df if c.startswith("cdf_")]
    print(summary(df, names))
    return 0


if __name__ == "__main__":
    sys.exit(main())
