"""Repose angle vs seed count and cylinder diameter at the paper's optimum, and `reduced` vs `paper`.

(The study of scatter, effects and information per CPU-hour against pile size, with every observable of
the run, is ``studies/pile_scale.py``, issue #20; this script stays for the angle-only scale series.)

At the paper's calibrated optimum (S5 friction_pw 0.310, S6 friction_pp 0.424, S7 rolling_friction_pp
0.085; other parameters at the defaults of :mod:`jaxdem.scenarios.lifted_cylinder`):

1. seed count: ``--counts`` seeds in a cylinder they fill to 1.5 diameters (``presets.fill_diameter``),
   the rest of the configuration from ``--preset`` (default ``reduced``);
2. cylinder diameter: ``--diameters`` (multiples of the fill diameter) at ``--fixed-count`` seeds;
3. preset check (``--compare-presets``): ``reduced`` against ``paper`` at two parameter sets (the optimum
   and the PB centre point with higher seed-seed friction), the claim being that they agree within
   2 degrees.  The ``paper`` preset is 2000 seeds: hours per run on a 2-core CPU, minutes on a GPU.

Each configuration is a resumable campaign (``<out-dir>/*.nc``); re-run the command to continue.  Writes
``scale.csv``, ``presets.csv``, ``report.md`` and ``repose_vs_scale.png`` (mean +- s.d. over replicates).

    python studies/repose_vs_scale.py [--counts 50 100 250 500] [--diameters 0.8 1.0 1.25]
                                      [--replicates 3] [--compare-presets] [--quiet]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from jaxdem.campaigns.run import run_repose_campaign  # noqa: E402
from jaxdem.scenarios.lifted_cylinder import remeasure_repose  # noqa: E402
from jaxdem.scenarios.lifted_cylinder.config import fill_diameter, get_preset  # noqa: E402

OPTIMUM = {"friction_pw": 0.310, "friction_pp": 0.424, "rolling_friction_pp": 0.085}
SECOND = {"friction_pw": 0.33, "friction_pp": 0.55, "rolling_friction_pp": 0.11}


def summarize(ds, **labels):
    g = ds["repose_angle"].values.ravel()
    im = ds["repose_angle_image"].values.ravel()
    return {**labels, "replicates": int(np.isfinite(g).sum()), "angle_mean": float(np.nanmean(g)),
            "angle_sd": float(np.nanstd(g, ddof=1)) if np.isfinite(g).sum() > 1 else float("nan"),
            "image_mean": float(np.nanmean(im)) if np.isfinite(im).any() else float("nan"),
            "image_sd": float(np.nanstd(im, ddof=1)) if np.isfinite(im).sum() > 1 else float("nan"),
            "silhouette_mean": float(np.nanmean(ds["repose_angle_silhouette"].values))
            if "repose_angle_silhouette" in ds else float("nan"),
            "pile_height_mm": float(np.nanmean(ds["pile_height"].values) * 1e3),
            "fill_height_D": float(np.nanmean(ds["fill_height"].values)
                                   / json.loads(ds.attrs["config"])["cylinder_diameter"]),
            "seeds_on_plate": float(ds["seeds_on_plate"].mean()), "at_rest": float(ds["at_rest"].mean()),
            "wall_seconds": float(ds["wall_seconds"].sum())}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="reduced")
    ap.add_argument("--counts", type=int, nargs="*", default=[50, 100, 250, 500])
    ap.add_argument("--diameters", type=float, nargs="*", default=[0.8, 1.0, 1.25])
    ap.add_argument("--fixed-count", type=int, default=None, help="seed count of the diameter series (preset's)")
    ap.add_argument("--replicates", type=int, default=3)
    ap.add_argument("--big-replicates", type=int, default=2,
                    help="replicates of configurations with more than 500 seeds (default 2)")
    ap.add_argument("--stiffness", type=float, nargs="*", default=[],
                    help="stiffness_scale values for the preset's seed count, with dt_fraction 0.2 (as `paper`); "
                         "with a count of 2000 this splits reduced -> paper into its two changes")
    ap.add_argument("--stiffness-replicates", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--compare-presets", action="store_true")
    ap.add_argument("--out-dir", default=str(ROOT / "studies" / "out" / "repose_vs_scale"))
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--report-only", action="store_true",
                    help="simulate nothing: report on the configurations already in the stores")
    a = ap.parse_args(argv)
    out = Path(a.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    base = get_preset(a.preset)
    design = {k: [v] for k, v in OPTIMUM.items()}
    rows = []

    def one(cfg, tag, replicates=None, **labels):
        # all replicates of one configuration run as one batch
        if replicates is None:
            replicates = a.replicates if cfg.n_seeds <= 500 else a.big_replicates
        if a.report_only:
            import xarray as xr

            if not (out / f"{tag}.nc").exists():
                print(f"{tag}: not run yet")
                return
            with xr.open_dataset(out / f"{tag}.nc") as f:
                ds = f.load()
        else:
            ds = run_repose_campaign(design, out / f"{tag}.nc", preset=cfg, replicates=replicates, seed=a.seed,
                                     batch_size=1, quiet=a.quiet)
        if "final_sphere_position" in ds:
            # the current measurement code and settings on the stored piles
            ds = remeasure_repose(ds, n_slices=base.n_slices, n_views=base.n_views, slice_width=base.slice_width)
        r = summarize(ds, series=labels.pop("series"), n_seeds=cfg.n_seeds, cylinder_diameter=cfg.cylinder_diameter,
                      **labels)
        rows.append(r)
        print(r, flush=True)

    for n in a.counts:
        cfg = base.replace(name=f"{base.name}_n{n}", n_seeds=n, cylinder_diameter=round(fill_diameter(n), 4))
        one(cfg, f"count_{n}", series="count", fill_ratio=1.5)
    n_fix = a.fixed_count or base.n_seeds
    for f in a.diameters:
        D = round(f * fill_diameter(n_fix), 4)
        cfg = base.replace(name=f"{base.name}_n{n_fix}_D{D * 1e3:.1f}mm", n_seeds=n_fix, cylinder_diameter=D)
        one(cfg, f"diameter_{n_fix}_{f:g}", series="diameter", fill_ratio=1.5 / f**3)
    for k in a.stiffness:
        cfg = base.replace(name=f"{base.name}_E{k:g}", stiffness_scale=k, dt_fraction=0.2)
        one(cfg, f"stiffness_{base.n_seeds}_{k:g}", replicates=a.stiffness_replicates, series="stiffness",
            fill_ratio=1.5, stiffness_scale=k)
    table = pd.DataFrame(rows)
    if "stiffness_scale" not in table:
        table["stiffness_scale"] = np.nan
    table["stiffness_scale"] = table["stiffness_scale"].fillna(base.stiffness_scale)
    table.to_csv(out / "scale.csv", index=False)
    lines = [f"# Repose angle vs scale at the paper optimum ({a.replicates} replicates, base preset {a.preset})", "",
             table.to_string(index=False)]
    # reduced -> paper split into its two changes (an indirect estimate; the direct run is --compare-presets)
    ref = table[(table.series == "count") & (table.n_seeds == base.n_seeds)]
    big = table[(table.series == "count") & (table.n_seeds == 2000)]
    stiff = table[(table.series == "stiffness") & (table.stiffness_scale == 1.0)]
    if len(ref) and (len(big) or len(stiff)):
        r0 = ref.iloc[0]
        se = lambda row: row.angle_sd / np.sqrt(row.replicates)  # noqa: E731
        lines += ["", f"## reduced -> paper, one change at a time (reference: {base.name}, "
                      f"{r0.angle_mean:.2f} +- {se(r0):.2f} deg, mean +- s.e.)", ""]
        total, var, n_changes = 0.0, 0.0, 0
        for lab, t in (("2000 seeds in the 1.5 D cylinder (same stiffness and dt fraction)", big),
                       ("full stiffness, dt 20 % Rayleigh (same seeds)", stiff)):
            if len(t):
                row = t.iloc[0]
                d = row.angle_mean - r0.angle_mean
                total += d
                var += se(row) ** 2
                n_changes += 1
                lines.append(f"- {lab}: {row.angle_mean:.2f} +- {se(row):.2f} deg, change {d:+.2f} +- "
                             f"{np.hypot(se(row), se(r0)):.2f} deg ({int(row.replicates)} replicates)")
        var += (n_changes * se(r0)) ** 2  # the reference enters each change
        if len(big) and len(stiff):
            lines.append(f"- both (additive estimate of paper - reduced): {total:+.2f} +- {np.sqrt(var):.2f} deg "
                         "(the claim: within 2 deg); not a run of the `paper` preset")
    if a.compare_presets:
        prow = []
        for label, p in (("optimum", OPTIMUM), ("second", SECOND)):
            for preset in ("reduced", "paper"):
                ds = run_repose_campaign({k: [v] for k, v in p.items()}, out / f"preset_{preset}_{label}.nc",
                                         preset=preset, replicates=a.replicates, seed=a.seed, batch_size=1,
                                         quiet=a.quiet)
                prow.append(summarize(ds, series="preset", preset=preset, parameters=label))
        pt = pd.DataFrame(prow)
        pt.to_csv(out / "presets.csv", index=False)
        lines += ["", "## reduced vs paper", "", pt.to_string(index=False)]
        for label in ("optimum", "second"):
            d = pt[(pt.parameters == label)].set_index("preset")["angle_mean"]
            lines.append(f"- {label}: reduced - paper = {d['reduced'] - d['paper']:+.2f} deg (claim: within 2 deg)")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axs = plt.subplots(1, 2, figsize=(9, 3.8))
        for ax, series, x, xl in ((axs[0], "count", "n_seeds", "seeds"), (axs[1], "diameter", "cylinder_diameter",
                                                                               "cylinder diameter (m)")):
            t = table[table.series == series]
            if len(t):
                ax.errorbar(t[x], t.angle_mean, yerr=t.angle_sd.fillna(0), fmt="o-", capsize=3, label="geometric")
                ax.errorbar(t[x], t.image_mean, yerr=t.image_sd.fillna(0), fmt="s--", capsize=3, label="image")
            ax.set_xlabel(xl)
            ax.set_ylabel("repose angle (deg)")
            ax.legend()
        axs[0].set_xscale("log")
        fig.tight_layout()
        fig.savefig(out / "repose_vs_scale.png", dpi=120)
    except Exception as exc:
        print(f"plot skipped: {exc}")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
