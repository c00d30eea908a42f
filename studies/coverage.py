"""Is the stated uncertainty honest, and better than the peers'? SBC over many truths on an emulator of the
2000-seed DEM (issue #38).  Each stage resumable; the report simulates nothing.

    python studies/coverage.py --stage emulator                 # fit + K-fold check of the emulator
    python studies/coverage.py --stage sbc --method fit         # demcal fit's loop, --truths 200 (resumable)
    python studies/coverage.py --stage sbc --method fit --workers 2   # the truths on 2 Dask workers at once
    python studies/coverage.py --stage sbc --method grainlearning [--gl-samples 16 --gl-iterations 5]
    python studies/coverage.py --stage sbc --method acces
    python studies/coverage.py --stage sbc --method multifidelity  # small (1000-seed) piles beside the 2000-seed
    python studies/coverage.py --stage mfk-check               # our co-kriging against smt's MFK, same piles
    python studies/coverage.py --stage report                   # studies/results/coverage/report.md

The emulator (:mod:`inference.sbc.emulator`, a ridge polynomial with one residual covariance, not a GP) is fitted
to every 2000-seed pile of one preset and rolling model that the studies hold with the lab's fixed parameters
(``--store``, repeatable; default: the ``medium`` / ``edem`` stores of the blind_A and paper-scale calibrations
that exist).  Its cost per pile is the stores' median CPU seconds, so every method's CPU-hours are the DEM's.
Each truth: uniform over the PB box, ``--lab-piles`` emulated lab piles, the method with ``--budget`` piles.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "studies"))

OUT = ROOT / "studies" / "results" / "coverage"
NAMES = ("friction_pw", "friction_pp", "rolling_friction_pp")
LOWER, UPPER = np.array([0.28, 0.30, 0.05]), np.array([0.38, 0.60, 0.17])
OBSERVABLES = ("repose_angle", "repose_angle_image", "repose_angle_silhouette", "pile_height", "pile_base_radius",
               "bulk_density", "fill_height")
DEFAULT_STORES = ("studies/results/lab_cases/blind_A/jaxdem/runs.nc",
                  "studies/results/paper_scale/run/fit_prior/runs.nc",
                  "studies/results/paper_scale/run/fit_flat/runs.nc")


def stage_emulator(a) -> dict:
    from jaxdem.campaigns.store import write_atomic
    from inference.sbc import fit_emulator, pile_table, validate

    stores = [ROOT / s for s in (a.store or DEFAULT_STORES) if (ROOT / s).exists()]
    if not stores:
        raise SystemExit("coverage: no store of 2000-seed piles found (--store PATH)")
    X, Y, src = pile_table(stores, NAMES, OBSERVABLES)
    for s in src:
        s["store"] = str(Path(s["store"]).relative_to(ROOT))
    ok = np.all(np.isfinite(Y), axis=1) & np.all((X >= LOWER) & (X <= UPPER), axis=1)
    X, Y = X[ok], Y[ok]
    em = fit_emulator(X, Y, NAMES, LOWER, UPPER, OBSERVABLES, source=", ".join(str(s.relative_to(ROOT))
                                                                                 for s in stores))
    val = validate(X, Y, NAMES, LOWER, UPPER, OBSERVABLES, folds=5, seed=a.seed)
    cost = _cpu_seconds_per_pile(stores)
    a.out.mkdir(parents=True, exist_ok=True)
    info = {**em.describe(), "cpu_seconds_per_pile": cost, "stores": src, "piles_used": int(len(X)),
            "validation_coverage": {q: dict(zip(["50", "90"], map(float, val["coverage"].sel(observable=q).values)))
                                    for q in OBSERVABLES}}
    (a.out / "emulator.json").write_text(json.dumps({"emulator": em.to_dict(), "info": info}, indent=1))
    write_atomic(val, a.out / "emulator_validation.nc")
    print(json.dumps(info["validation_coverage"], indent=1))
    return info


def _cpu_seconds_per_pile(stores) -> float:
    import xarray as xr

    v = []
    for s in stores:
        with xr.open_dataset(s) as ds:
            if "cpu_seconds" in ds:
                v.extend(np.ravel(ds["cpu_seconds"].values).tolist())
    v = np.asarray(v, float)
    return float(np.median(v[np.isfinite(v)])) if np.isfinite(v).any() else float("nan")


def load_emulator(out: Path):
    """The emulator of ``stage_emulator`` (refitted from its stores: the fit is deterministic)."""
    from inference.sbc import fit_emulator, pile_table

    info = json.loads((out / "emulator.json").read_text())["info"]
    stores = [ROOT / s["store"] if not Path(s["store"]).is_absolute() else Path(s["store"]) for s in info["stores"]]
    X, Y, _ = pile_table(stores, NAMES, OBSERVABLES)
    ok = np.all(np.isfinite(Y), axis=1) & np.all((X >= LOWER) & (X <= UPPER), axis=1)
    em = fit_emulator(X[ok], Y[ok], NAMES, LOWER, UPPER, OBSERVABLES, source=info["source"])
    return em, info


def method_of(a, cost: float):
    from inference.fit.loop import QUICK_SAMPLER
    from inference.sbc.methods import acces_method, fit_method, grainlearning_method

    if a.method == "fit":
        loop = dict(QUICK_SAMPLER) if a.quick else None
        return fit_method(batch=a.batch, loop_sampler=loop, final_sampler=dict(QUICK_SAMPLER, max_steps=3000)
                          if a.quick else None, cpu_seconds_per_pile=cost, kernel=a.kernel,
                          length_scales=a.gp_hyperparameters, surrogate_errors=a.surrogate_errors,
                          likelihood=a.likelihood)
    if a.method == "grainlearning":
        return grainlearning_method(num_samples=a.gl_samples, num_iter=a.gl_iterations, cpu_seconds_per_pile=cost)
    if a.method == "acces":
        return acces_method(num_solutions=a.acces_solutions, cpu_seconds_per_pile=cost)
    if a.method == "classical":
        from inference.sbc.classical import classical_method

        return classical_method(replicates=a.classical_replicates, cpu_seconds_per_pile=cost)
    if a.method == "multifidelity":
        from inference.fit.loop import QUICK_SAMPLER
        from inference.sbc.multifidelity import multifidelity_method

        small, ratio = load_small_emulator(load_emulator(a.out)[0])
        quick = dict(QUICK_SAMPLER) if a.quick else None
        return multifidelity_method(small, batch=a.batch, small_batch=2 * a.batch, cost_small=ratio * cost,
                                    cost_high=cost, loop_sampler=quick,
                                    final_sampler=dict(QUICK_SAMPLER, max_steps=3000) if a.quick else None,
                                    kernel=a.kernel, length_scales=a.gp_hyperparameters,
                                    surrogate_errors=a.surrogate_errors, likelihood=a.likelihood)
    raise SystemExit(f"coverage: --method {a.method!r} is not one of fit, grainlearning, acces, classical, "
                     "multifidelity")


#: the small pile of the multi-fidelity method: 1000 seeds, the size whose effects track rolling friction
#: (fidelity.md) and that carries the most information per CPU-hour in the pile-scale study (edem)
SMALL_SEEDS = 1000


def load_small_emulator(em):
    """``(small-pile emulator, its CPU per pile over the 2000-seed pile's)`` from the pile-scale study's edem
    piles at 1000 and 2000 seeds (:mod:`inference.sbc.two_fidelity`) and its cost table."""
    import pandas as pd

    from inference.sbc.two_fidelity import fit_small_pile_emulator
    from pile_scale import settings

    piles = pd.read_csv(PILE_SCALE / "piles.csv")
    piles = piles[piles.model == "edem"]
    small = fit_small_pile_emulator(em, piles, {s["setting"]: s["params"] for s in settings()}, n_seeds=SMALL_SEEDS)
    cost = pd.read_csv(PILE_SCALE / "cost.csv").set_index(["n_seeds", "model"])["cpu_s_per_pile_used"]
    return small, float(cost[(SMALL_SEEDS, "edem")] / cost[(2000, "edem")])


def stage_sbc(a):
    from inference.sbc import coverage_table, run_sbc

    em, info = load_emulator(a.out)
    label = a.label or a.method
    if a.workers is not None and a.workers < 1:
        raise SystemExit(f"coverage: --workers {a.workers} is out of range: allowed >= 1")
    from jaxdem.campaigns.dask import resolve_client

    # truths in parallel (each one task, seeded by its index alone: the rows are those of a serial run)
    where = a.scheduler or ("local" if (a.workers or 1) > 1 else None)
    with resolve_client(where, a.workers if where == "local" else None) as client:
        ds = run_sbc(method_of(a, info["cpu_seconds_per_pile"]), em, a.out / label, n_truths=a.truths,
                     n_lab=a.lab_piles, budget=a.budget, seed=a.seed, method_name=label,
                     attrs={"command": " ".join(sys.argv)}, client=client)
    print(coverage_table(ds).to_string(index=False))


PILE_SCALE = ROOT / "studies" / "results" / "pile_scale"
#: observables with a length: compared relative to each size's level at the optimum (inference.sbc.fidelity)
LENGTHS = ("pile_height", "pile_base_radius")


def stage_fidelity(a) -> None:
    """Item 3b's first question, from the pile-scale study (no DEM): do the effects of a smaller pile track the
    2000-seed ones, per parameter and observable? Writes ``fidelity.csv`` and ``fidelity.md`` under ``--out``."""
    import pandas as pd
    import xarray as xr

    from inference.sbc.fidelity import effect_tracking, tracking_summary

    effects = pd.read_csv(PILE_SCALE / "effects.csv")
    levels_ds = xr.open_dataset(PILE_SCALE / "analysis.nc")
    cost = pd.read_csv(PILE_SCALE / "cost.csv").set_index(["n_seeds", "model"])["cpu_s_per_pile_used"]
    obs = [o for o in OBSERVABLES if o in set(effects.observable)]
    tables, lines = [], []
    for model in ("edem", "cdt"):
        lv = {(int(n), o): float(levels_ds.setting_mean.sel(model=model, setting="optimum", n_seeds=n, observable=o))
              for n in levels_ds.n_seeds.values for o in obs}
        t = effect_tracking(effects, model, obs, relative=LENGTHS, levels=lv).assign(model=model)
        tables.append(t)
        summ = tracking_summary(t)
        lines += [f"### `{model}`", "",
                  "| small pile | factor | tracks the 2000-seed effects | largest abs z | not on |",
                  "|---|---|---|---|---|"]
        lines += [f"| {r.n_seeds} seeds | {r.factor} | {'yes' if r.tracks else 'no'} | {r.max_abs_z:.2f} | {r.not_on} |"
                  for r in summ.itertuples()]
        for n in sorted(t.n_seeds.unique()):
            if (n, model) in cost.index and (2000, model) in cost.index:
                lines.append(f"\nCPU per pile: {n} seeds {cost[(n, model)]:.0f} s against 2000 seeds "
                             f"{cost[(2000, model)]:.0f} s (ratio {cost[(n, model)] / cost[(2000, model)]:.2f}).")
        lines.append("")
    a.out.mkdir(parents=True, exist_ok=True)
    pd.concat(tables).to_csv(a.out / "fidelity.csv", index=False)
    head = ["# Which small pile could stand in for the 2000-seed pile? (issue #38, item 3b)", "",
            "From the pile-scale study's effects (`studies/results/pile_scale/effects.csv`: PB high - low at 250, "
            "1000, 2000 seeds, 6 shared packings per setting; no new DEM). z = (effect_small - effect_2000) / "
            "sqrt(se_small^2 + se_2000^2); a size tracks a factor on an observable when |z| <= 2 and, where the "
            "2000-seed effect acts (|effect| >= 2 s.e.), the small one acts with the same sign; pile height and "
            "base radius relative to each size's level at the optimum. Command: `python studies/coverage.py "
            "--stage fidelity`; rows in `fidelity.csv`.", ""]
    (a.out / "fidelity.md").write_text("\n".join(head + lines) + "\n")
    print("\n".join(lines))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stage", choices=("emulator", "sbc", "fidelity", "mfk-check", "report"), required=True)
    ap.add_argument("--method", default="fit")
    ap.add_argument("--label", default=None, help="the method's folder under --out (default: the method)")
    ap.add_argument("--store", action="append", help="a runs store of 2000-seed piles (repeatable)")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--truths", type=int, default=200)
    ap.add_argument("--budget", type=int, default=60)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--lab-piles", type=int, default=6)
    ap.add_argument("--quick", action="store_true", help="fit: the quick sampler (said in the report)")
    ap.add_argument("--kernel", default="quad+matern52", help="fit, multifidelity: the GPs' kernel (surrogate.gp)")
    from inference.fit.likelihood import FORMS
    from surrogate.gp import HYPERPARAMETERS

    ap.add_argument("--gp-hyperparameters", default="integrated", choices=HYPERPARAMETERS,
                    help="fit, multifidelity: the GPs' hyper-parameters (inference.fit.FitSettings.length_scales)")
    ap.add_argument("--surrogate-errors", default="correlated", choices=("correlated", "independent"),
                    help="fit, multifidelity: the GPs' errors across observables (inference.fit.FitSettings)")
    ap.add_argument("--likelihood", default="gaussian", choices=FORMS,
                    help="fit, multifidelity: the likelihood's form (inference.fit.likelihood.FORMS)")
    ap.add_argument("--gl-samples", type=int, default=16)
    ap.add_argument("--gl-iterations", type=int, default=5)
    ap.add_argument("--acces-solutions", type=int, default=8)
    ap.add_argument("--classical-replicates", type=int, default=2, help="classical: piles per design run")
    ap.add_argument("--mfk-small", type=int, default=24, help="mfk-check: small piles per replicate")
    ap.add_argument("--mfk-high", type=int, default=8, help="mfk-check: 2000-seed piles per replicate (nested)")
    ap.add_argument("--mfk-replicates", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=None, help="sbc: truths on N local Dask workers at once")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS", help="sbc: truths on an existing Dask cluster")
    a = ap.parse_args(argv)
    if a.stage == "emulator":
        stage_emulator(a)
    elif a.stage == "sbc":
        stage_sbc(a)
    elif a.stage == "fidelity":
        stage_fidelity(a)
    elif a.stage == "mfk-check":
        from coverage_mfk import stage_mfk_check

        stage_mfk_check(a)
    else:
        from coverage_report import write_report

        write_report(a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
