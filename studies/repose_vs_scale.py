"""Repose angle vs seed count and cylinder diameter at the paper's optimum, and `reduced` vs `paper`.

At the paper's calibrated optimum (S5 friction_pw 0.310, S6 friction_pp 0.424, S7 rolling_friction_pp
0.085; other parameters at the defaults of :mod:`jaxdem.repose`):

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
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from jaxdem.presets import fill_diameter, get_preset  # noqa: E402
from jaxdem.repose import run_repose_campaign  # noqa: E402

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
            "fill_height_D": float(np.nanmean(ds["fill_height"].values) / float(ds.attrs.get("cylinder_diameter", "nan")))
            if "cylinder_diameter" in ds.attrs else float("nan"),
            "seeds_on_plate": float(ds["seeds_on_plate"].mean()), "at_rest": float(ds["at_rest"].mean()),
            "wall_seconds": float(ds["wall_seconds"].sum())}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="reduced")
    ap.add_argument("--counts", type=int, nargs="*", default=[50, 100, 250, 500])
    ap.add_argument("--diameters", type=float, nargs="*", default=[0.8, 1.0, 1.25])
    ap.add_argument("--fixed-count", type=int, default=None, help="seed count of the diameter series (preset's)")
    ap.add_argument("--replicates", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--compare-presets", action="store_true")
    ap.add_argument("--out-dir", default=str(ROOT / "studies" / "out" / "repose_vs_scale"))
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    out = Path(a.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    base = get_preset(a.preset)
    design = {k: [v] for k, v in OPTIMUM.items()}
    rows = []

    def one(cfg, tag, **labels):
        # all replicates of one configuration run as one batch
        ds = run_repose_campaign(design, out / f"{tag}.nc", preset=cfg, replicates=a.replicates, seed=a.seed,
                                 batch_size=1, quiet=a.quiet)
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
    table = pd.DataFrame(rows)
    table.to_csv(out / "scale.csv", index=False)
    lines = [f"# Repose angle vs scale at the paper optimum ({a.replicates} replicates, base preset {a.preset})", "",
             table.to_string(index=False)]
    if a.compare_presets:
        prow = []
        for label, p in (("optimum", OPTIMUM), ("second", SECOND)):
            for preset in ("reduced", "paper"):
                ds = run_repose_campaign({k: [v] for k, v in p.items()}, out / f"preset_{preset}_{label}.nc",
                                         preset=preset, replicates=a.replicates, seed=a.seed, batch_size=1, quiet=a.quiet)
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
