"""Our DEM against the paper's EDEM: the 15 Plackett-Burman and 17 Box-Behnken settings of Tao et al. (2023).

Every parameter of each row of Table 2 (PB: S1..S9; Young's modulus converted from MPa to Pa) and Table 5
(BBD: S5, S6, S7; the other parameters at the defaults of :mod:`jaxdem.scenarios.lifted_cylinder`, i.e. the measured
material values and the PB centre point, since the paper does not print them) is simulated with the
lifted-cylinder test (default preset ``reduced``, 2 replicates), through resumable campaigns (re-run the
same command to continue after an interruption).  Compared with the EDEM angles printed in Tables 2 and 5:
RMSE, bias (ours - EDEM), Pearson correlation, and the PB significance ranking our DEM gives (the same
ANOVA as the paper's Table 3, :func:`surrogate.screening.analyze_pb_table`) against the paper's (S6, S7
very significant, S5 significant, the rest not).  Nothing is tuned to these numbers.

    python studies/dem_vs_edem.py [--preset reduced] [--replicates 2] [--out-dir studies/out/dem_vs_edem]
                                  [--design pb bbd] [--limit N] [--quiet]

Writes ``<out-dir>/{pb,bbd}_runs.nc`` (campaign stores), ``comparison.csv``, ``pb_anova.csv``,
``report.md`` and ``dem_vs_edem.png``.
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
from jaxdem.scenarios.lifted_cylinder import DEFAULTS, PARAMETERS, remeasure_repose  # noqa: E402, F401

PAPER_SIGNIFICANCE = {"friction_pp": "**", "rolling_friction_pp": "**", "friction_pw": "*"}  # Table 3


def paper_designs():
    from surrogate.paper_data import load_table2_pb, load_table5_bbd

    pb = load_table2_pb().to_dataframe().reset_index()
    pb["youngs_modulus"] = pb["youngs_modulus"] * 1e6  # MPa -> Pa
    bbd = load_table5_bbd().to_dataframe().reset_index()
    return {"pb": pb, "bbd": bbd}


def stats(ours, paper):
    ok = np.isfinite(ours) & np.isfinite(paper)
    d = ours[ok] - paper[ok]
    r = float(np.corrcoef(ours[ok], paper[ok])[0, 1]) if ok.sum() > 2 else float("nan")
    return {"n": int(ok.sum()), "rmse": float(np.sqrt(np.mean(d**2))) if d.size else float("nan"),
            "bias": float(d.mean()) if d.size else float("nan"), "pearson_r": r}


def bbd_section(ds, out):
    """Quadratic response surface of our BBD piles (every replicate a run) next to the paper's fit of
    Table 5: term p-values, R^2, lack of fit, and where our surface reaches the measured 25.34 deg."""
    from surrogate.paper_data import bbd_factors, load_table5_bbd
    from surrogate.rsm import fit_quadratic

    factors = bbd_factors()
    names = [f.name for f in factors]
    R = ds.sizes["replicate"]
    X = np.repeat(np.c_[[ds[n].values for n in names]].T, R, axis=0)
    y = ds["repose_angle"].values.reshape(-1)
    ok = np.isfinite(y)
    ours = fit_quadratic(X[ok], y[ok], factors, response="repose_angle")
    paper_ds = load_table5_bbd()
    paper = fit_quadratic(np.c_[[paper_ds[n].values for n in names]].T, paper_ds["repose_angle"].values, factors,
                          response="repose_angle")
    tab = pd.DataFrame({"p (ours)": ours.anova["p"], "p (paper Table 5)": paper.anova["p"]})
    tab.to_csv(out / "bbd_anova.csv")
    lines = ["", "## Box-Behnken response surface: ours (every replicate pile a run) vs the paper's Table 5", "",
             f"- ours: R^2 {ours.r2:.3f}, adj {ours.adj_r2:.3f}, lack of fit p {ours.lack_of_fit['p']:.3g}, "
             f"residual sd {ours.std_dev:.2f} deg, n = {int(ok.sum())}",
             f"- paper: R^2 {paper.r2:.3f}, adj {paper.adj_r2:.3f}, lack of fit p {paper.lack_of_fit['p']:.3g}, "
             f"residual sd {paper.std_dev:.2f} deg, n = 17", "",
             "| term | p (ours) | p (paper) |", "|---|---|---|"]
    for t in ours.anova.index:
        if t in ("Cor Total", "Residual", "Pure Error"):
            continue
        po, pp = ours.anova.loc[t, "p"], paper.anova.loc[t, "p"] if t in paper.anova.index else float("nan")
        lines.append(f"| {t} | {po:.3g} | {pp:.3g} |")
    try:
        from surrogate.optimize import optimize_target

        sol = optimize_target(ours, 25.34)
        lines += ["", "- our surface and the measured 25.34 deg (paper's choice: 0.310, 0.424, 0.085):", "```",
                  sol.summary(), "```"]
    except Exception as exc:  # the target may lie outside our surface's range
        lines += ["", f"- our surface and the target 25.34 deg: {exc}"]
    return lines



def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="reduced")
    ap.add_argument("--replicates", type=int, default=2)
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--packing", default="per_run", choices=["per_run", "shared"],
                    help="per_run (default): independent packings for every run and replicate, so centre points "
                         "replicate; shared: common random numbers")
    ap.add_argument("--design", nargs="+", default=["pb", "bbd"], choices=["pb", "bbd"])
    ap.add_argument("--limit", type=int, default=None, help="only the first N rows of each design (a partial study)")
    ap.add_argument("--out-dir", default=str(ROOT / "studies" / "out" / "dem_vs_edem"))
    ap.add_argument("--no-image", action="store_true")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--report-only", action="store_true",
                    help="simulate nothing: report on the runs already in the stores (e.g. while a campaign runs)")
    a = ap.parse_args(argv)
    out = Path(a.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    designs = paper_designs()
    from jaxdem.scenarios.lifted_cylinder.config import get_preset

    m_cfg = get_preset(a.preset)  # the measurement settings of the preset as the code has them now
    rows, summary = [], {}
    results = {}
    for name in a.design:
        df = designs[name]
        if a.limit:
            df = df.iloc[: a.limit]
        params = [c for c in df.columns if c in PARAMETERS]
        design = df[["run", *params]]
        if a.report_only:
            import xarray as xr

            store = out / f"{name}_runs.nc"
            if not store.exists():
                print(f"{store}: no runs yet")
                continue
            with xr.open_dataset(store) as f:
                ds = f.load()
            df = df[df["run"].isin(ds["run"].values)]
            ds = ds.sel(run=df["run"].values)
        else:
            ds = run_repose_campaign(design, out / f"{name}_runs.nc", preset=a.preset, replicates=a.replicates,
                                     seed=a.seed, batch_size=a.batch_size, quiet=a.quiet,
                                     measure_image=not a.no_image, packing=a.packing)
        if "final_sphere_position" in ds:
            # measure the stored piles with the current measurement code (cheap; the store keeps what the
            # code of its day measured)
            ds = remeasure_repose(ds, measure_image=not a.no_image, n_slices=m_cfg.n_slices, n_views=m_cfg.n_views,
                                  slice_width=m_cfg.slice_width)
            ds.drop_vars(["final_sphere_position", "sphere_radius"]).to_netcdf(out / f"{name}_measured.nc")
        results[name] = ds
        ours = ds["repose_angle"].mean("replicate").values
        ours_img = ds["repose_angle_image"].mean("replicate").values
        sd = (ds["repose_angle"].std("replicate", ddof=1).values if ds.sizes["replicate"] > 1
              else np.full(len(ours), np.nan))
        paper = df.set_index("run").loc[ds["run"].values, "repose_angle"].to_numpy()
        for k, run in enumerate(ds["run"].values):
            rows.append({"design": name, "run": int(run), "edem": paper[k], "jaxdem": ours[k], "jaxdem_sd": sd[k],
                         "jaxdem_image": ours_img[k], **{p: float(ds[p].values[k]) for p in params}})
        summary[name] = {"geometric": stats(ours, paper), "image": stats(ours_img, paper)}
        if "repose_angle_silhouette" in ds:
            summary[name]["silhouette"] = stats(ds["repose_angle_silhouette"].mean("replicate").values, paper)
        # the two measurements of every single pile
        g = ds["repose_angle"].values.ravel()
        im = ds["repose_angle_image"].values.ravel()
        d = (g - im)[np.isfinite(g - im)]
        agree = {"piles": int(d.size), "mean_diff": float(d.mean()) if d.size else float("nan"),
                 "max_abs_diff": float(np.abs(d).max()) if d.size else float("nan"),
                 "within_1.5_deg": int((np.abs(d) <= 1.5).sum())}
        if "repose_angle_silhouette" in ds:
            ds_ = (ds["repose_angle_silhouette"].values.ravel() - g)
            ds_ = ds_[np.isfinite(ds_)]
            agree["silhouette_minus_geometric_mean"] = float(ds_.mean()) if ds_.size else float("nan")
            agree["silhouette_minus_geometric_sd"] = float(ds_.std(ddof=1)) if ds_.size > 1 else float("nan")
        if ds.sizes["replicate"] > 1:
            agree["replicate_sd_pooled"] = float(np.sqrt(np.nanmean(
                ds["repose_angle"].var("replicate", ddof=1).values)))
        summary[name]["measurement"] = agree
    table = pd.DataFrame(rows)
    table.to_csv(out / "comparison.csv", index=False)
    lines = [f"# jaxdem vs EDEM (Tao et al. 2023), preset `{a.preset}`, {a.replicates} replicates "
             f"({a.packing} packings)", ""]
    for name, s in summary.items():
        g, im = s["geometric"], s["image"]
        lines.append(f"- {name.upper()}: n = {g['n']}, RMSE {g['rmse']:.2f} deg, bias {g['bias']:+.2f} deg, "
                     f"r = {g['pearson_r']:.2f} (image: RMSE {im['rmse']:.2f}, bias {im['bias']:+.2f}, "
                     f"r = {im['pearson_r']:.2f})")
    lines += ["", "## The two measurements of each pile", "",
              "| design | piles | geometric - image: mean | max abs | within 1.5 deg | silhouette - geometric "
              "(mean, sd) | replicate sd (pooled) |", "|---|---|---|---|---|---|---|"]
    for name, s_ in summary.items():
        m = s_["measurement"]
        lines.append(f"| {name.upper()} | {m['piles']} | {m['mean_diff']:+.2f} | {m['max_abs_diff']:.2f} | "
                     f"{m['within_1.5_deg']}/{m['piles']} | "
                     f"{m.get('silhouette_minus_geometric_mean', float('nan')):+.2f}, "
                     f"{m.get('silhouette_minus_geometric_sd', float('nan')):.2f} | "
                     f"{m.get('replicate_sd_pooled', float('nan')):.2f} |")
    lines += ["", f"Geometric: {m_cfg.n_slices} slices of {m_cfg.slice_width * 1e3:g} mm; image: the same slabs "
              f"rendered at {m_cfg.n_views} azimuths and measured by the photo routine; silhouette: the whole pile "
              "rendered (a camera's view, as the lab photo of the measured 25.34 deg)."]
    if "pb" in results and results["pb"].sizes["run"] == 15:
        from surrogate.paper_data import factors_from_levels, load_table2_pb, pb_levels_used
        from surrogate.screening import analyze_pb_table

        pb = load_table2_pb().to_dataframe().reset_index().set_index("run")
        ours = results["pb"]["repose_angle"].mean("replicate").to_series()
        pb["repose_angle"] = ours.loc[pb.index].to_numpy()
        factors = factors_from_levels(pb_levels_used())
        res = analyze_pb_table(pb.reset_index(), factors, "repose_angle")
        anova = res.anova.copy()
        anova.to_csv(out / "pb_anova.csv")
        lines += ["", "## Plackett-Burman significance (our DEM vs paper Table 3)", "",
                  "| parameter | F (ours) | p (ours) | ours | paper |", "|---|---|---|---|---|"]
        for p in PARAMETERS:
            pv = float(anova.loc[p, "p"])
            mark = "**" if pv < 0.01 else "*" if pv < 0.05 else ""
            lines.append(f"| {p} ({PARAMETERS[p].symbol}) | {float(anova.loc[p, 'F']):.2f} | {pv:.4f} | {mark} | "
                         f"{PAPER_SIGNIFICANCE.get(p, '')} |")
        order = anova.loc[list(PARAMETERS), "F"].sort_values(ascending=False)
        lines += ["", "ranking by F (ours): " + ", ".join(f"{PARAMETERS[p].symbol}" for p in order.index),
                  "ranking by F (paper): S6, S7, S5, S3, S9, S4, S8, S1, S2"]
    else:
        lines += ["", "PB significance ranking: needs all 15 PB runs (not run here)."]
    if "bbd" in results and results["bbd"].sizes["run"] == 17:
        lines += bbd_section(results["bbd"], out)
    (out / "report.md").write_text("\n".join(lines) + "\n")
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 5))
        for name, mk in (("pb", "o"), ("bbd", "s")):
            t = table[table.design == name]
            if len(t):
                ax.errorbar(t.edem, t.jaxdem, yerr=t.jaxdem_sd.fillna(0), fmt=mk, label=name.upper(), capsize=2)
        lo, hi = np.nanmin(table[["edem", "jaxdem"]].values) - 2, np.nanmax(table[["edem", "jaxdem"]].values) + 2
        ax.plot([lo, hi], [lo, hi], "k--", lw=1)
        ax.set_xlabel("EDEM repose angle (paper), deg")
        ax.set_ylabel(f"jaxdem repose angle ({a.preset}), deg")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "dem_vs_edem.png", dpi=120)
    except Exception as exc:  # plotting is optional
        print(f"plot skipped: {exc}")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
