"""jaxdem's rolling models against LIGGGHTS 3.8 on the same lifted-cylinder scenario (issue #21).

    python studies/rolling_cross_check.py [--preset reduced] [--models cdt epsd] [--packings 6]
        [--workers 2] [--out studies/results/rolling_cross_check] [--report-only]

jaxdem's ``epsd`` is written as LIGGGHTS' ``rolling_friction epsd2`` (rolling spring k_r = 2.25 k_n mu_r^2 R*^2,
torque capped at mu_r R* F_n, no rolling dashpot) but the pair had never been run side by side.  This study
runs both engines (:mod:`jaxdem.campaigns.engines`: ``jaxdem`` and ``liggghts``) on the same preset, at the paper
optimum with ``rolling_friction_pp`` at the low and the high level of the Plackett-Burman box, for each
rolling model (``cdt``, the pair already compared by the twin benchmark, is the control), each on
``--packings`` random packings of its own generator (jaxdem's packing generator, LIGGGHTS' ``insert/pack``:
the packings are not paired across codes, so differences are compared with their Welch standard errors).

For each model and observable (geometric and silhouette angle, bulk density of the settled fill) the report
gives each code's mean, s.d. and s.e. per level, the jaxdem - LIGGGHTS difference per level, and each code's
rolling-friction effect (high - low) with its s.e.  The question: is ``epsd`` vs ``epsd2`` as close as ``cdt``
vs ``cdt``?  Every pile goes through a resumable campaign store ``<out>/<engine>_<model>.nc``; a rerun simulates
only missing piles.  Writes ``<out>/report.md`` and ``<out>/summary.json``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ENGINES = ("jaxdem", "liggghts")
OBSERVABLES = {"repose_angle": "deg", "repose_angle_silhouette": "deg", "bulk_density": "kg m-3"}
FACTOR = "rolling_friction_pp"


def parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="reduced")
    p.add_argument("--models", nargs="+", default=["cdt", "epsd"], choices=["cdt", "epsd", "none"])
    p.add_argument("--packings", type=int, default=6)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=ROOT / "studies" / "results" / "rolling_cross_check")
    p.add_argument("--report-only", action="store_true", help="simulate nothing: report the stores")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    if a.packings < 2:
        p.error(f"--packings {a.packings}: at least 2 (a standard error needs two packings)")
    if a.workers < 1:
        p.error(f"--workers {a.workers}: at least 1")
    return a


def design() -> pd.DataFrame:
    """The paper optimum with rolling_friction_pp at the PB box's low and high level (two runs)."""
    from inference.virtual.lab import default_truth, pb_factors

    box = {f.name: f for f in pb_factors()}[FACTOR]
    opt = default_truth().values
    return pd.DataFrame([{**opt, FACTOR: float(box.low)}, {**opt, FACTOR: float(box.high)}])


def store(a, engine: str, model: str) -> Path:
    return a.out / f"{engine}_{model}.nc"


def simulate(a) -> None:
    """Every (engine, model) store, each on a Dask cluster of ``--workers`` pinned workers."""
    import contextlib

    from jaxdem.campaigns.dask import resolve_client
    from jaxdem.campaigns.run import run_campaign

    a.out.mkdir(parents=True, exist_ok=True)
    ctx = resolve_client("local", a.workers) if a.workers > 1 else contextlib.nullcontext(None)
    with ctx as client:
        for model in a.models:
            for engine in ENGINES:
                run_campaign("lifted_cylinder", design(), store(a, engine, model), engine=engine, preset=a.preset,
                             replicates=a.packings, seed=a.seed, batch_size=1, quiet=a.quiet, client=client,
                             options=dict(packing="shared"), rolling_model=model)


def _stats(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)]
    n = len(x)
    sd = float(np.std(x, ddof=1)) if n > 1 else float("nan")
    return {"n": n, "mean": float(np.mean(x)) if n else float("nan"), "sd": sd, "se": sd / np.sqrt(n)}


def _diff(a: dict, b: dict) -> dict:
    return {"value": a["mean"] - b["mean"], "se": float(np.hypot(a["se"], b["se"]))}


def summarise(a) -> dict:
    """Per model, engine, observable and level: n, mean, s.d., s.e.; differences and effects."""
    out = {}
    for model in a.models:
        cell = {}
        for engine in ENGINES:
            with xr.open_dataset(store(a, engine, model)) as ds:
                ds = ds.load()
            levels = ds[FACTOR].values
            lo, hi = int(np.argmin(levels)), int(np.argmax(levels))
            cell[engine] = {q: {"low": _stats(ds[q].values[lo]), "high": _stats(ds[q].values[hi])}
                            for q in OBSERVABLES if q in ds}
            cell[engine]["cpu_seconds_median"] = float(np.nanmedian(ds["cpu_seconds"].values)) \
                if "cpu_seconds" in ds else float("nan")
            for q in OBSERVABLES:
                if q in ds:
                    cell[engine][q]["effect"] = _diff(cell[engine][q]["high"], cell[engine][q]["low"])
        cell["difference"] = {q: {lv: _diff(cell["jaxdem"][q][lv], cell["liggghts"][q][lv]) for lv in ("low", "high")}
                              for q in OBSERVABLES if q in cell["jaxdem"] and q in cell["liggghts"]}
        out[model] = cell
    return out


def _z(d: dict) -> str:
    """|difference| / s.e. as text ('-' where the s.e. is zero: identical values in both codes' packings)."""
    return f"{abs(d['value']) / d['se']:.1f}" if d["se"] > 0 else "-"


def report(a, s: dict) -> str:
    lo, hi = design()[FACTOR].tolist()
    lines = ["# jaxdem rolling models against LIGGGHTS 3.8 (issue #21)", "",
             f"Preset `{a.preset}`, paper optimum with {FACTOR} {lo} (low) and {hi} (high), "
             f"{a.packings} packings per level and code (each code its own packing generator: not paired). "
             "Mean +- s.e.; differences and effects with Welch s.e.", "",
             "Command: `python studies/rolling_cross_check.py " + " ".join(sys.argv[1:]) + "`", ""]
    for model, cell in s.items():
        lig = {"cdt": "cdt", "epsd": "epsd2", "none": "off"}[model]
        lines += [f"## jaxdem `{model}` vs LIGGGHTS `{lig}`", "",
                  "| observable | level | jaxdem | LIGGGHTS | jaxdem - LIGGGHTS | |diff|/s.e. |",
                  "|---|---|---|---|---|---|"]
        for q, unit in OBSERVABLES.items():
            if q not in cell["difference"]:
                continue
            for lv in ("low", "high"):
                j, g, d = cell["jaxdem"][q][lv], cell["liggghts"][q][lv], cell["difference"][q][lv]
                lines.append(f"| {q} ({unit}) | {lv} | {j['mean']:.2f} +- {j['se']:.2f} (n {j['n']}) | "
                             f"{g['mean']:.2f} +- {g['se']:.2f} (n {g['n']}) | {d['value']:+.2f} +- {d['se']:.2f} | "
                             f"{_z(d)} |")
        lines += ["", f"Effect of {FACTOR} {lo} -> {hi} (high - low):", "",
                  "| observable | jaxdem | LIGGGHTS |", "|---|---|---|"]
        for q, unit in OBSERVABLES.items():
            if q in cell["difference"]:
                j, g = cell["jaxdem"][q]["effect"], cell["liggghts"][q]["effect"]
                lines.append(f"| {q} ({unit}) | {j['value']:+.2f} +- {j['se']:.2f} | "
                             f"{g['value']:+.2f} +- {g['se']:.2f} |")
        lines += ["", f"Median process CPU seconds per pile: jaxdem {cell['jaxdem']['cpu_seconds_median']:.0f}, "
                  f"LIGGGHTS {cell['liggghts']['cpu_seconds_median']:.0f}.", ""]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    a = parse(argv)
    if not a.report_only:
        simulate(a)
    s = summarise(a)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "summary.json").write_text(json.dumps(s, indent=1))
    text = report(a, s)
    (a.out / "report.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
