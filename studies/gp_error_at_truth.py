"""Which GP treatment states its error honestly at the SBC truths?  Offline, on the fits' own designs (issue #38).

``studies/coverage_diagnosis.py`` found the fit's surrogate part over-confident: at the true parameters theta* the
GP's error of the mean response, mu(theta*) - GP(theta*), runs above its stated s.d.  Each try of a remedy there
reruns 40 fits (~15 min of both cores).  Here the designs those fits chose (``<work>/truth_<i>/plan.csv``) are
re-simulated with the same seeded emulator piles, and only the GPs are refitted, one treatment at a time, so a
remedy is measured in seconds per truth.  The fit's adaptive design depends on its GP, so the final check of a
remedy stays the diagnosis and the SBC; this only ranks the candidates.

Per truth and observable: z = (mu(theta*) - GP mean) / GP s.d. (of the mean response). Honest: mean z^2 ~ 1
(the squared distance over m observables ~ chi^2_m).

    python studies/gp_error_at_truth.py --work studies/results/coverage/diagnosis/work --truths 40 --workers 2

Treatments: the fitted GP (``plugin``), its length scales integrated over the library's grid (``integrated``)
and a wider one (``integrated_wide``), every hyper-parameter sampled (``hyper_mcmc``: 24 draws; ``hyper_mcmc_8``:
8; :func:`surrogate.gp.sample_hyperparameters`), for each ``--kernels``.  The committed table
(``studies/results/coverage/diagnosis/gp_error_at_truth.csv``, ~25 min of both cores) was made by this file's
first version (commit a05a4cb), whose sampler was the library's algorithm inlined (same walkers, steps and
burn-in; the 24 and 8 draws from one chain): a rerun draws other hyper-parameters, not another method.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "studies"))


def _parts_predict(parts, xc):
    """Mixture moments of the latent mean at coded ``xc`` over ``[(w, sklearn GPR)]`` (each part's own noise
    removed)."""
    ms, vs, ws = [], [], []
    for w, r in parts:
        m, sd = r.predict(xc, return_std=True)
        noise = r.kernel_.k2.noise_level * r._y_train_std**2
        ms.append(m[0])
        vs.append(max(sd[0] ** 2 - noise, 0.0))
        ws.append(w)
    ws, ms, vs = np.array(ws) / np.sum(ws), np.array(ms), np.array(vs)
    mbar = ws @ ms
    return float(mbar), float(np.sqrt(ws @ (vs + (ms - mbar) ** 2)))


def treatments(gp):
    """``{name: [(w, sklearn GPR)]}`` for one fitted GP."""
    from surrogate.gp import integrate_length_scales, sample_hyperparameters

    out = {"plugin": [(1.0, gp.gpr)], "integrated": integrate_length_scales(gp).mixture}
    wide = integrate_length_scales(gp, factors=(0.125, 0.18, 0.25, 0.35, 0.5, 0.71, 1.0, 1.41, 2.0))
    out["integrated_wide"] = wide.mixture
    out["hyper_mcmc"] = sample_hyperparameters(gp, n_parts=24, seed=gp.seed).mixture
    out["hyper_mcmc_8"] = sample_hyperparameters(gp, n_parts=8, seed=gp.seed).mixture
    return out


def one_truth(i: int, work: Path, seed: int = 0, kernels=("quad+matern52", "quad+matern32")) -> list[dict]:
    from coverage import load_emulator
    from inference.sbc.coverage import EmulatedSimulator, _uniform_draw
    from surrogate.gp import fit_gp

    em, _ = load_emulator(ROOT / "studies" / "results" / "coverage")
    rng = np.random.default_rng([int(seed), i])
    truth = _uniform_draw(em.lower, em.upper)(rng)
    plan = pd.read_csv(work / f"truth_{i:04d}" / "plan.csv")
    X = plan[list(em.names)].to_numpy(float)
    Y = EmulatedSimulator(em, seed=int(seed) * 100_000 + i).piles(X, plan["run"].to_numpy())
    mu = em.mean(truth[None])[0]
    xc = (2.0 * (truth - em.lower) / (em.upper - em.lower) - 1.0)[None]
    rows = []
    for kern in kernels:
        for j, q in enumerate(em.observables):
            gp = fit_gp(X, Y[:, j], em.lower, em.upper, em.names, kernel=kern, seed=int(seed) * 100_000 + i,
                        n_restarts=2, response=q)
            for name, parts in treatments(gp).items():
                m, s = _parts_predict(parts, xc)
                rows.append(dict(truth=i, kernel=kern, treatment=name, observable=q, z=(mu[j] - m) / max(s, 1e-300),
                                 sd=s, error=mu[j] - m, noise_sd=float(np.sqrt(gp.noise_variance))))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=ROOT / "studies" / "results" / "coverage" / "diagnosis" / "work")
    ap.add_argument("--truths", type=int, default=40)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--kernels", default="quad+matern52,quad+matern32", help="comma-separated (surrogate.gp)")
    ap.add_argument("--out", type=Path, default=ROOT / "studies" / "results" / "coverage" / "diagnosis" /
                    "gp_error_at_truth.csv")
    a = ap.parse_args(argv)
    kernels = tuple(a.kernels.split(","))
    idx = [i for i in range(a.truths) if (a.work / f"truth_{i:04d}" / "plan.csv").exists()]
    rows = []
    if a.workers > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(a.workers) as ex:
            for r in ex.map(one_truth, idx, [a.work] * len(idx), [0] * len(idx), [kernels] * len(idx)):
                rows += r
    else:
        for i in idx:
            rows += one_truth(i, a.work, 0, kernels)
    df = pd.DataFrame(rows)
    df.to_csv(a.out, index=False)
    df["z2"] = df["z"] ** 2
    per = df.groupby(["kernel", "treatment", "truth"])["z2"].sum().groupby(["kernel", "treatment"])
    m = df["observable"].nunique()
    print(f"{len(idx)} truths; squared distance over {m} observables (chi^2_{m}: mean {m}, median {m - 2 / 3:.2f})")
    print(pd.DataFrame({"mean": per.mean(), "median": per.median(),
                        "cover90_per_obs": df.assign(c=df["z"].abs() < 1.645).groupby(["kernel", "treatment"])["c"]
                        .mean()}).to_string())
    print(df.groupby(["kernel", "treatment", "observable"])["z2"].mean().unstack().round(2).to_string())
    return 0


if __name__ == "__main__":
    sys.exit(main())
