"""``python studies/coverage.py --stage mfk-check``: the project's AR(1) co-kriging (:mod:`surrogate.cokriging`)
against smt's MFK (the maintained library the issue names first; ``pip install smt==2.15.0``, the
``multifidelity`` extra) on the same emulated piles: a nested design of ``--mfk-small`` small (1000-seed) and
``--mfk-high`` 2000-seed piles per replicate, every observable; beside them a GP of the 2000-seed piles alone and
one of as many 2000-seed piles as the same CPU buys.  Scored on 500 held-out points against the 2000-seed
emulator's mean: RMSE over the 2000-seed pile's noise s.d., coverage of the 90 % interval of the mean, fit
CPU seconds (all in one process, one after the other).  Writes ``mfk_check.csv`` and ``mfk_check.md`` under
``--out``."""
from __future__ import annotations

import time

import numpy as np
import pandas as pd

from coverage import LOWER, NAMES, OBSERVABLES, UPPER, load_emulator, load_small_emulator

N_TEST = 500


def _md_table(df: pd.DataFrame) -> str:
    from inference.paper.report import _md_table as md

    return md(df)


def _mfk(Xs, ys, Xh, yh, seed: int):
    """smt MFK on coded inputs, noise estimated per level; (predict(X) -> (mean, sd), seconds)."""
    from smt.applications.mfk import MFK

    def code(X):
        return 2 * (X - LOWER) / (UPPER - LOWER) - 1

    t = time.process_time()
    m = MFK(theta0=[1.0] * len(NAMES), theta_bounds=[1e-2, 1e2], eval_noise=True, noise0=[[1e-2], [1e-2]],
            noise_bounds=[1e-6, 1e2], n_start=5, hyper_opt="Cobyla", print_global=False, seed=int(seed))
    m.set_training_values(code(Xs), ys[:, None], name=0)
    m.set_training_values(code(Xh), yh[:, None])
    m.train()
    sec = time.process_time() - t

    def predict(X):
        return m.predict_values(code(X)).ravel(), np.sqrt(np.clip(m.predict_variances(code(X)).ravel(), 0, None))

    return predict, sec


def _timed(fn):
    t = time.process_time()
    out = fn()
    return out, time.process_time() - t


def _one(em, small, ratio, rep: int, n_small: int, n_high: int, with_smt: bool) -> list:
    from scipy.stats import qmc

    from inference.sbc.multifidelity import _maximin
    from surrogate.cokriging import fit_cokriging
    from surrogate.gp import fit_gp

    rng = np.random.default_rng([rep, 17])
    Xs = LOWER + (UPPER - LOWER) * qmc.LatinHypercube(d=len(NAMES), seed=rng).random(n_small)
    Xh = Xs[_maximin(em.coded(Xs), n_high)]
    n_eq = n_high + int(round(n_small * ratio))
    Xeq = np.vstack([Xh, LOWER + (UPPER - LOWER) * rng.random((n_eq - n_high, len(NAMES)))])
    Ys, Yh = small.sample(Xs, rng), em.sample(Xh, rng)
    Yeq = np.vstack([Yh, em.sample(Xeq[n_high:], rng)])
    Xt = LOWER + (UPPER - LOWER) * rng.random((N_TEST, len(NAMES)))
    truth = em.mean(Xt)
    rows = []
    for j, q in enumerate(OBSERVABLES):
        fits = {"co-kriging (ours)": _timed(lambda: fit_cokriging(Xs, Ys[:, j], Xh, Yh[:, j], LOWER, UPPER, NAMES,
                                                                    seed=rep).mean_sd),
                f"GP of the {n_high} 2000-seed piles": _timed(lambda: fit_gp(Xh, Yh[:, j], LOWER, UPPER, NAMES,
                                                                             n_restarts=2, seed=rep).predict),
                f"GP of {n_eq} 2000-seed piles (same CPU)": _timed(lambda: fit_gp(Xeq, Yeq[:, j], LOWER, UPPER,
                                                                                  NAMES, n_restarts=2,
                                                                                  seed=rep).predict)}
        if with_smt:
            fits["smt MFK"] = _mfk(Xs, Ys[:, j], Xh, Yh[:, j], rep)
        for name, (predict, sec) in fits.items():
            mu, sd = predict(Xt)
            rows.append({"replicate": rep, "observable": q, "surrogate": name,
                         "rmse_over_noise": float(np.sqrt(np.mean((mu - truth[:, j]) ** 2)) / em.sd[j]),
                         "cover_90": float(np.mean(np.abs(mu - truth[:, j]) <= 1.645 * sd)), "fit_cpu_seconds": sec})
    return rows


def stage_mfk_check(a) -> pd.DataFrame:
    try:
        import smt  # noqa: F401
        with_smt = True
    except ImportError:
        with_smt = False
        print("mfk-check: smt is not installed (pip install smt==2.15.0): ours and the GPs only")
    em, _ = load_emulator(a.out)
    small, ratio = load_small_emulator(em)
    rows = []
    for rep in range(a.mfk_replicates):
        rows += _one(em, small, ratio, rep, a.mfk_small, a.mfk_high, with_smt)
        print(f"mfk-check: replicate {rep + 1} of {a.mfk_replicates} done", flush=True)
    t = pd.DataFrame(rows)
    a.out.mkdir(parents=True, exist_ok=True)
    t.to_csv(a.out / "mfk_check.csv", index=False)
    g = t.groupby(["surrogate", "observable"]).median(numeric_only=True).drop(columns="replicate")
    summ = t.groupby("surrogate").median(numeric_only=True).drop(columns="replicate")
    lines = ["# Co-kriging: ours against smt's MFK (issue #38, item 3b)", "",
             f"Command: `python studies/coverage.py --stage mfk-check --mfk-small {a.mfk_small} --mfk-high "
             f"{a.mfk_high} --mfk-replicates {a.mfk_replicates}`. Per replicate a nested design of {a.mfk_small} "
             f"1000-seed and {a.mfk_high} 2000-seed emulated piles (the two-fidelity emulator of "
             "`inference.sbc.two_fidelity`), every observable; scored on 500 held-out points against the 2000-seed "
             "emulator's mean. rmse_over_noise: RMSE of the predicted mean over the 2000-seed pile's noise s.d.; "
             "cover_90: share of points whose true mean lies inside the 90 % interval; fit_cpu_seconds: the CPU "
             "time of one fit (this process, every thread), one after the other in one process. "
             f"The same CPU as the nested design buys {a.mfk_high + int(round(a.mfk_small * ratio))} 2000-seed piles "
             f"(CPU ratio {ratio:.2f}).", "", "## Median over observables and replicates", "",
             _md_table(summ.reset_index()), "", "## Per observable (median over replicates)", "",
             _md_table(g.reset_index()), ""]
    (a.out / "mfk_check.md").write_text("\n".join(lines))
    print(summ.to_string())
    return t
