"""The report of ``studies/coverage.py``: per method the coverage of the 50 / 90 / 94 % intervals and the 94 % HDI,
the rank test's p per parameter, the median error, piles and CPU-hours; rank histograms and error against the
piles spent.  Reads ``OUT/<method>/sbc.nc``; simulates nothing."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import xarray as xr


def _methods(out: Path) -> dict:
    return {p.parent.name: xr.open_dataset(p).load() for p in sorted(out.glob("*/sbc.nc"))}


def error_against_piles(ds: xr.Dataset, grid, parameter: int | None = None) -> np.ndarray:
    """Median over truths of the largest parameter error / prior range (or parameter ``parameter``'s) after
    ``grid`` piles (the method's trace: its estimate after each iteration)."""
    T = ds["truth_value"].values
    span = np.asarray(json.loads(ds.attrs["upper"])) - np.asarray(json.loads(ds.attrs["lower"]))
    out = np.full((len(T), len(grid)), np.nan)
    for i, tr in enumerate(ds["trace"].values):
        try:
            steps = json.loads(str(tr))
        except json.JSONDecodeError:  # cut by the fixed-width store of run_sbc before 2026-12-25: left out (NaN)
            continue
        for g, n in enumerate(grid):
            seen = [e for p, e in steps if p <= n]
            if seen:
                e = np.abs(np.asarray(seen[-1]) - T[i]) / span
                out[i, g] = np.max(e) if parameter is None else e[parameter]
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # piles before a method's first estimate: NaN
        return np.nanmedian(out, axis=0)


def budget_to_error(ds: xr.Dataset, target: float = 0.1, grid=None, parameter: int | None = None) -> tuple:
    """``(piles, CPU-hours)`` after which the median over truths of the largest parameter error / range (or
    parameter ``parameter``'s) stays at or below ``target`` (NaN where it never does within the method's budget);
    CPU-hours at the method's median CPU per pile."""
    grid = np.arange(1, int(ds["piles"].max()) + 1) if grid is None else np.asarray(grid)
    err = error_against_piles(ds, grid, parameter)
    bad = ~(err <= target)  # NaN (no estimate yet) counts as not reached
    if bad[-1]:
        return float("nan"), float("nan")
    n = float(grid[np.nonzero(bad)[0][-1] + 1]) if bad.any() else float(grid[0])
    per = float(np.median(ds["cpu_hours"].values / np.maximum(ds["piles"].values, 1)))
    return n, n * per


#: what each `demcal fit` store of the SBC is (its folder under studies/results/coverage/)
LABEL_NOTES = {
    "fit_quick_plugin": "`demcal fit` before the changes the SBC led to (the lab's plug-in s.d., the GPs' fitted "
                        "length scales, surrogate errors independent across observables; quick sampler).",
    "fit_quick": "after the first two changes (`studies/coverage_diagnosis.py`, docs/inference.md): the lab s.d. "
                 "widened to the Student-t's 90 % interval, the GPs' length scales integrated over; Matern 5/2; "
                 "surrogate errors still independent.",
    "fit_quick_sampled": "as fit_quick with every GP hyper-parameter sampled for the final posterior and the "
                         "Matern 3/2 kernel (surrogate errors independent); stopped early for the next change.",
    "fit_quick_refit_corr": "fit_quick's own piles (its folders copied, each fit resumed: the final posterior "
                            "redone, no new pile where the fit had spent its budget) with the surrogates' errors "
                            "correlated as the piles (`inference.fit.likelihood`, the default since 2026-12-25): "
                            "the likelihood change alone, paired with fit_quick truth by truth.",
    "fit_quick_refit_sampled": "fit_quick's own piles as fit_quick_refit_corr, with every GP hyper-parameter "
                               "sampled for the final posterior, Matern 3/2, errors correlated.",
    "fit_quick_implaus": "a fresh SBC (new loops) with the likelihood in history matching's implausibility form "
                         "in the loop and for the final posterior (`--likelihood implausibility`: the GPs' variance "
                         "in the distance, not in the log-determinant; `studies/fit_grid_posterior.py` found that "
                         "term moving friction_pw's posterior to where the GPs are sure); defaults otherwise.",
    "fit_quick_implaus_gauss": "fit_quick_implaus's own piles (the loop's designs made under the implausibility "
                               "form), the final posterior in the default Gaussian form: history matching's design, "
                               "then the calibration.",
}


def write_report(out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from inference.sbc import coverage_table

    out = Path(out)
    runs = _methods(out)
    emu = json.loads((out / "emulator.json").read_text())["info"] if (out / "emulator.json").exists() else {}
    lines = ["# Simulation-based calibration: coverage of every method on an emulator of the 2000-seed DEM", "",
             "Written by `python studies/coverage.py --stage report`.", ""]
    if emu:
        lines += [f"Emulator: {emu.get('family')}, fitted to {emu.get('piles_used')} piles of {emu.get('source')}; "
                  f"cost {emu.get('cpu_seconds_per_pile', float('nan')):.0f} CPU-s per pile. Held-out (5-fold) "
                  "coverage of its 50 / 90 % predictive intervals:", "",
                  "| observable | 50 % | 90 % |", "|---|---|---|"]
        lines += [f"| {q} | {c['50']:.2f} | {c['90']:.2f} |" for q, c in emu["validation_coverage"].items()]
        lines.append("")
    lines += ["| method | truths | parameter | cover 50 % | cover 90 % | cover 94 % | cover HDI 94 % | rank p | "
              "median error / range | median HDI width / range | median piles | median CPU-h |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    fig, axes = plt.subplots(len(runs) or 1, 3, figsize=(10, 2.6 * max(1, len(runs))), squeeze=False)
    for r, (name, ds) in enumerate(runs.items()):
        t = coverage_table(ds)
        for _, row in t.iterrows():
            lines.append(f"| {name} | {row['truths']} | {row['parameter']} | {row['cover_50']:.2f} | "
                         f"{row['cover_90']:.2f} | {row['cover_94']:.2f} | {row['cover_hdi94']:.2f} | "
                         f"{row['rank_p']:.3g} | {row['median_error']:.3f} | "
                         f"{row.get('median_hdi_width', float('nan')):.3f} | {float(ds['piles'].median()):.0f} | "
                         f"{float(ds['cpu_hours'].median()):.2f} |")
        for j, p in enumerate(ds["parameter"].values):
            ax = axes[r, j]
            rk = ds["rank"].sel(parameter=p).values
            rk = rk[rk >= 0]
            if len(rk):
                ax.hist(rk, bins=10, range=(-0.5, int(ds.attrs.get("n_rank", 99)) + 0.5), color="C0")
                ax.axhline(len(rk) / 10, color="k", lw=0.8, ls="--")
            else:
                ax.text(0.5, 0.5, "no ranks (no posterior)", ha="center", transform=ax.transAxes)
            ax.set_title(f"{name}: {p}", fontsize=9)
            ax.set_xlabel("rank of the truth")
    fig.tight_layout()
    fig.savefig(out / "rank_histograms.png", dpi=150)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    grid = np.arange(4, 201, 4)
    for name, ds in runs.items():
        ax.plot(grid, error_against_piles(ds, grid), label=name)
    ax.axhline(0.1, color="k", lw=0.8, ls="--")
    ax.set_xlabel("piles spent (2000 seeds; multifidelity: their CPU)")
    ax.set_ylabel("median largest error / PB range")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "error_vs_budget.png", dpi=150)
    plt.close(fig)
    lines += ["", "Budget to 10 % error: the piles after which the median over truths of the largest parameter error "
              "(|estimate - truth| / PB range, the method's estimate after each of its iterations) stays <= 0.1; "
              "CPU-hours at the method's median CPU per pile; 'not reached' within its budget.", "",
              "| method | largest of the three: piles, CPU-h | " + " | ".join(
                  f"{p}: piles, CPU-h" for p in next(iter(runs.values()))["parameter"].values) + " |",
              "|---|---|" + "---|" * 3] if runs else []
    for name, ds in runs.items():
        cells = []
        for j in (None, *range(ds.sizes["parameter"])):
            n, h = budget_to_error(ds, parameter=j)
            cells.append(f"{n:.0f}, {h:.2f}" if np.isfinite(n) else "not reached")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    dem = out / "dem_truths" / "report.md"
    if dem.exists():
        body = dem.read_text().split("\n", 2)[2]  # its table, without its title
        lines += ["", "## Back on the real DEM (`studies/dem_truths.py`)", "", body.strip()]
    lines += ["", "median HDI width: blank for stores written before the width was recorded and for methods without "
              "a posterior or HDI. multifidelity: 'piles' counts its 2000-seed piles; its 1000-seed piles are in its "
              "CPU-h and in the notes of each truth (`sbc.nc`); its error trace is against 2000-seed piles' worth of "
              "CPU.", ""]
    lines += [f"- {k}: {v}" for k, v in LABEL_NOTES.items() if (out / k / "sbc.nc").exists()]
    lines += ["", "![rank histograms](rank_histograms.png)", "",
              "![error against budget](error_vs_budget.png)", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
