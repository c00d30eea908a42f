"""Does the reduced stiffness (and its longer time step) move the repose angle?  ``paper`` against ``medium``
at the paper optimum on the same packings (issue #19).

    python studies/paper_vs_medium.py [--packings 2] [--workers 2] [--out studies/results/paper_vs_medium]
        [--report-only]

``paper`` is the full Young's modulus at 0.2 of the Rayleigh time step; ``medium`` is the same 2000 seeds at
``stiffness_scale`` 0.1 and 0.4 of the Rayleigh step (:data:`jaxdem.scenarios.lifted_cylinder.config.PRESETS`).
Every other difference between the two presets is aligned on ``medium``'s values by configuration changes
(:data:`ALIGN`: cylinder diameter, settle and rest times, rest speed); what remains is the stiffness, the
time step and the rest-check interval (``chunk_steps``: 5000 x 2.0e-6 s = 0.010 s in ``paper``, 1000 x 1.3e-5 s
= 0.013 s in ``medium``).  Both presets run the paper optimum (friction_pw 0.31, friction_pp 0.424,
rolling_friction_pp 0.085, the rest at the campaign defaults) on ``--packings`` packings, one pile per run
with ``packing="per_run"``: run k has packing seed ``1000 k`` in both presets, so the piles are paired by
packing (the packing generator does not depend on the stiffness).  One pile per Dask worker, each pinned
to one core; resumable stores ``<out>/paper.nc`` and ``<out>/medium.nc``.

Report ``<out>/report.md`` (+ ``summary.json``): per packing both presets' geometric, image and silhouette
angles, pile height, bulk density, at-rest flags and process CPU seconds; the paired differences
(paper - medium) with mean, s.d. and s.e.; and the difference against ``medium``'s packing scatter.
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

from studies._common import add_run_options, check_run_options, sample_stats  # noqa: E402

#: the configuration changes that give ``paper`` medium's geometry and phase times
ALIGN = {"cylinder_diameter": 0.0247, "settle_time": 0.3, "rest_time": 0.6, "rest_speed": 3e-3}
OPTIMUM = {"friction_pw": 0.31, "friction_pp": 0.424, "rolling_friction_pp": 0.085}
OBSERVABLES = {"repose_angle": "deg", "repose_angle_image": "deg", "repose_angle_silhouette": "deg",
               "pile_height": "m", "bulk_density": "kg m-3", "cpu_seconds": "s"}
PRESETS = ("paper", "medium")


def parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_run_options(p, ROOT / "studies" / "results" / "paper_vs_medium", packings=2)
    a = p.parse_args(argv)
    check_run_options(p, a, "a paired s.d. needs two packings")
    return a


def config(preset: str) -> dict:
    """The configuration changes of ``preset`` (``paper``: :data:`ALIGN`; ``medium``: none)."""
    return dict(ALIGN) if preset == "paper" else {}


def simulate(a) -> None:
    """``medium`` first (minutes), then ``paper`` (~40 min per pile per core), one pile per worker."""
    from jaxdem.campaigns.dask import local_client
    from jaxdem.campaigns.run import run_campaign

    a.out.mkdir(parents=True, exist_ok=True)
    design = pd.DataFrame([OPTIMUM] * a.packings)
    with local_client(a.workers) as client:
        for preset in ("medium", "paper"):
            run_campaign("lifted_cylinder", design, a.out / f"{preset}.nc", preset=preset, replicates=1, seed=0,
                         batch_size=1, quiet=a.quiet, client=client, options=dict(packing="per_run"),
                         **config(preset))


def _per_pile(da) -> np.ndarray:
    """One value per pile (run; one replicate each): ``da[:, 0]``, or ``da`` for a per-run variable."""
    v = np.asarray(da.values, float)
    return v[:, 0] if v.ndim == 2 else v


def summarise(a) -> dict:
    """Per observable: both presets' values per packing, their statistics and the paired differences."""
    ds = {}
    for preset in PRESETS:
        with xr.open_dataset(a.out / f"{preset}.nc") as d:
            ds[preset] = d.load()
    seeds = [ds[p]["packing_seed"].values[:, 0] for p in PRESETS]
    if not np.array_equal(*seeds):
        raise ValueError(f"the stores' packings differ ({seeds[0]} vs {seeds[1]}): not paired")
    out = {"packing_seed": seeds[0].tolist(), "config": {p: config(p) for p in PRESETS},
           "dt": {p: float(ds[p].attrs.get("dt", np.nan)) for p in PRESETS},
           "at_rest": {p: ds[p]["at_rest"].values[:, 0].astype(bool).tolist() for p in PRESETS if "at_rest" in ds[p]}}
    for q in OBSERVABLES:
        if not all(q in ds[p] for p in PRESETS):
            continue
        v = {p: _per_pile(ds[p][q]) for p in PRESETS}
        out[q] = {**{p: {"values": v[p].tolist(), **sample_stats(v[p])} for p in PRESETS},
                  "difference": sample_stats(v["paper"] - v["medium"])}
    return out


def report(a, s: dict) -> str:
    lines = ["# `paper` vs `medium` at the paper optimum on the same packings (issue #19)", "",
             f"Paper optimum {OPTIMUM}; `paper` with --config {ALIGN} (medium's geometry and phase times); "
             f"packing seeds {s['packing_seed']}; time steps {s['dt']} s; at rest {s['at_rest']}.", "",
             "Command: `python studies/paper_vs_medium.py " + " ".join(sys.argv[1:]) + "`", "",
             "| observable | paper (per packing) | medium (per packing) | paper - medium: mean +- s.e. (s.d.) | "
             "medium s.d. |", "|---|---|---|---|---|"]
    for q, unit in OBSERVABLES.items():
        if q not in s:
            continue
        c, f = s[q], (lambda x: f"{x:.4g}")
        d = c["difference"]
        lines.append(f"| {q} ({unit}) | {', '.join(map(f, c['paper']['values']))} | "
                     f"{', '.join(map(f, c['medium']['values']))} | "
                     f"{d['mean']:+.4g} +- {d['se']:.3g} ({d['sd']:.3g}) | {c['medium']['sd']:.3g} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    a = parse(argv)
    if not a.report_only:
        simulate(a)
    s = summarise(a)
    (a.out / "summary.json").write_text(json.dumps(s, indent=1))
    text = report(a, s)
    (a.out / "report.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
