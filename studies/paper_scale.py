"""The paper's case at the paper's scale (issue #37, item 2): calibrate the measured 25.34 deg (10 photos) with
jaxdem at 2000 seeds (``medium``, the default ``edem`` rolling model, EDEM's), friction_pw / friction_pp /
rolling_friction_pp in the paper's PB ranges, the other parameters at the measured values; with ``demcal fit``
(once with the inclined-plane frictions as priors, once flat) and with the paper's classical procedure
(PB -> ascent -> BBD -> RSM -> solution set, :func:`inference.virtual.classical.classical_procedure`); then the
paper's optimum, our MAPs and the classical estimate simulated side by side.

    python studies/paper_scale.py --stage all [--workers 2] [--out studies/results/paper_scale/run]

Stages (each resumable, each its own stores under ``--out``; ``--stage report`` simulates nothing):
``fit_prior``, ``fit_flat``, ``classical``, ``optimum``, ``report``.  The report
(``studies/results/paper_scale/report.md``) also recomputes the prior fit's posterior for other assumed photo
s.d.s on the same piles (no DEM).

Assumptions, said in the report: the paper gives no s.d. of its ten photos: ``--photo-sd`` (default 1.0 deg, one
photo) with n = 10; the photos are compared with the simulated whole-pile silhouette angle; the inclined-plane
priors are normal(0.326, ``--prior-sd``) for friction_pw and normal(0.493, ``--prior-sd``) for friction_pp
(the paper gives no s.d. of its inclined-plane frictions either), truncated to the PB ranges.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

OUT = Path("studies/results/paper_scale/run")
REPORT = Path("studies/results/paper_scale")
#: the paper's measured angle and its ten photos (a published reference: inference.paper.published)
OBSERVED, N_PHOTOS = 25.34, 10
#: inclined-plane frictions of the paper (seed-steel, seed-seed), the priors' centres
INCLINED = {"friction_pw": 0.326, "friction_pp": 0.493}
PB = {"friction_pw": (0.28, 0.38), "friction_pp": (0.30, 0.60), "rolling_friction_pp": (0.05, 0.17)}
STAGES = ("fit_prior", "fit_flat", "classical", "optimum", "report")
#: the points of the optimum stage and their run ids in its store
OPTIMUM_RUNS = {"paper optimum": 0, "fit_prior MAP": 1, "fit_flat MAP": 2, "classical estimate": 3}


def _factors():
    from surrogate.coding import Factor

    return [Factor(n, lo, hi) for n, (lo, hi) in PB.items()]


def _lab(photo_sd: float):
    from inference.fit import Lab

    return Lab(("repose_angle_silhouette",), np.array([OBSERVED]), np.array([photo_sd]), np.array([N_PHOTOS]), None,
               "Tao et al. 2023: 25.34 deg, mean of 10 photos", "observations",
               notes=[f"the paper's photo s.d. is not reported: assumed {photo_sd:g} deg per photo, n = {N_PHOTOS}",
                      "the photos are compared with the simulated whole-pile silhouette angle"])


def run_fit_stage(a, name: str, client):
    """``fit_prior`` or ``fit_flat``: :func:`inference.fit.run_fit` into ``out/<name>``."""
    from inference.fit import CampaignSimulator, FitSettings, run_fit, write_outputs
    from inference.paper.published import PAPER

    priors = {n: (v, a.prior_sd) for n, v in INCLINED.items()} if name == "fit_prior" else {}
    st = FitSettings(_factors(), ("repose_angle_silhouette",), a.budget, batch=a.batch, priors=priors, seed=a.seed)
    out = a.out / name
    sim = CampaignSimulator(out / "runs.nc", _factors(), {}, preset=a.preset, options={"measure_image": True,
                            "store_positions": False}, seed=a.seed, client=client, workers=a.workers)
    lab = _lab(a.photo_sd)
    res = run_fit(sim, lab, st, out, progress=not a.quiet, log=print)
    ref = {"paper optimum": {n: float(v) for n, v in PAPER["optimum"].items()}}
    return write_outputs(res, lab, out, engine="jaxdem", preset=a.preset, config={}, references=ref)


def run_classical_stage(a, client):
    from inference.virtual.classical import classical_procedure
    from inference.virtual.lab import DemRunner, StageSeeds

    runner = DemRunner(a.out / "classical", preset=a.preset, batch_size=2 * a.workers, seeds=StageSeeds(a.seed),
                       workers=a.workers if client is not None else 1, store_positions=False,
                       campaign_kwargs={"client": client} if client is not None else {}, quiet=a.quiet)
    cl = classical_procedure(runner, OBSERVED, replicates=a.replicates, verify_replicates=a.verify, seed=a.seed)
    summary = {"significant": list(cl.significant), "estimate": cl.estimate, "verification": cl.verification,
               "runs": cl.runs, "total_piles": cl.total_runs, "dem_seconds": cl.dem_seconds,
               "solution_ranges": {k: list(map(float, v)) for k, v in cl.solution.ranges.items()},
               "reachable": bool(cl.solution.reachable), "notes": cl.notes}
    (a.out / "classical" / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
    return summary


def run_optimum_stage(a, client):
    """The paper's optimum, each fit's MAP and the classical estimate, on ``--verify`` new packings each."""
    from inference.paper.published import PAPER
    from inference.virtual.lab import PARAMETER_NAMES, DemRunner, StageSeeds, design_frame

    from jaxdem.scenarios import get_scenario

    fixed = get_scenario("lifted_cylinder").defaults
    points = {"paper optimum": {**fixed, **{n: float(v) for n, v in PAPER["optimum"].items()}}}
    for name in ("fit_prior", "fit_flat"):
        p = a.out / name / "summary.json"
        if p.exists():
            points[f"{name} MAP"] = {**fixed, **json.loads(p.read_text())["map"]}
    p = a.out / "classical" / "summary.json"
    if p.exists():
        points["classical estimate"] = json.loads(p.read_text())["estimate"]
    runner = DemRunner(a.out / "optimum", preset=a.preset, batch_size=a.verify * a.workers, seeds=StageSeeds(a.seed),
                       workers=a.workers if client is not None else 1, store_positions=False,
                       campaign_kwargs={"client": client} if client is not None else {}, quiet=a.quiet)
    labels = list(points)
    X = np.array([[points[k][n] for n in PARAMETER_NAMES] for k in labels])
    design = design_frame(X, PARAMETER_NAMES, {}, 0)
    design["run"] = [OPTIMUM_RUNS[k] for k in labels]  # one run id per point, whichever exist yet
    ds = runner.run("optimum", "verify", design, a.verify)
    (a.out / "optimum" / "labels.json").write_text(json.dumps({k: OPTIMUM_RUNS[k] for k in labels}))
    return ds


def parse(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stage", default="all", choices=(*STAGES, "all"))
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--report-dir", type=Path, default=REPORT)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--budget", type=int, default=40, help="piles per fit (default 40)")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--replicates", type=int, default=2, help="piles per classical design point (default 2)")
    ap.add_argument("--verify", type=int, default=4, help="packings per point of the optimum stage (default 4)")
    ap.add_argument("--photo-sd", type=float, default=1.0)
    ap.add_argument("--prior-sd", type=float, default=0.03)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", default="medium", help="DEM preset (default medium; tiny checks the machinery)")
    ap.add_argument("--quiet", action="store_true")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    from jaxdem.campaigns.compile_cache import enable_compilation_cache
    from jaxdem.campaigns.dask import local_client

    a = parse(argv)
    enable_compilation_cache()
    stages = STAGES if a.stage == "all" else (a.stage,)
    with local_client(a.workers if set(stages) - {"report"} else 1) as client:
        for st in stages:
            print(f"== stage {st}", flush=True)
            if st in ("fit_prior", "fit_flat"):
                run_fit_stage(a, st, client)
            elif st == "classical":
                run_classical_stage(a, client)
            elif st == "optimum":
                run_optimum_stage(a, client)
    if "report" in stages:
        from paper_scale_report import write_report

        write_report(a)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
