"""Back on the real DEM (issue #38, item 4): known truths at 2000 seeds, calibrated with ``demcal fit`` (a) and
GrainLearning 2 (c) with jaxdem in the loop, to check the emulator's SBC verdicts against the DEM itself.

    python studies/dem_truths.py --stage lab           [--truths 2 --workers 2]   # 6 lab piles per truth
    python studies/dem_truths.py --stage fit           # demcal fit --lab truth_<t>/lab.nc (the shell command)
    python studies/dem_truths.py --stage grainlearning # GrainLearning's filter, the DEM in its callback
    python studies/dem_truths.py --stage report        # studies/results/coverage/dem_truths/report.md
    python studies/dem_truths.py --commands            # the lab and fit stages as shell commands

Each stage is resumable (every pile in a campaign store under ``truth_<t>/``; GrainLearning is seeded, so a
resumed filter asks for the same points and reads them back).  The truths: uniform over the PB box, seeded
(``--seed``, recorded in ``truths.json``), ``medium`` / ``edem`` (the emulator's preset and model), everything
else at the ``demcal simulate`` defaults; the lab: ``demcal simulate`` at the truth, 6 runs with their own
packings (``--packing per_run --seed 0``), like ``shared/lab/blind_A``.  Budget: 60 piles each (GrainLearning:
16 samples x 3 iterations = 48, its iterations capped by the budget as in the SBC).
"""
from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
OUT = ROOT / "studies" / "results" / "coverage" / "dem_truths"
PB = {"friction_pw": (0.28, 0.38), "friction_pp": (0.30, 0.60), "rolling_friction_pp": (0.05, 0.17)}
LAB_PILES = 6


def truths(n: int, seed: int) -> list[dict]:
    """Truth ``t``: uniform over the PB box from ``default_rng([seed, t])``."""
    out = []
    for t in range(int(n)):
        u = np.random.default_rng([int(seed), t]).random(len(PB))
        out.append({k: round(float(lo + (hi - lo) * ui), 4) for (k, (lo, hi)), ui in zip(PB.items(), u)})
    return out


def _rel(p: Path) -> str:
    try:
        return str(p.relative_to(ROOT))
    except ValueError:
        return str(p)


def lab_command(a, t: int) -> list:
    d = a.out / f"truth_{t}"
    return ["demcal", "simulate", "--preset", a.preset, "--design", _rel(d / "lab_design.csv"), "--packing",
            "per_run", "--seed", "0", "--batch-size", "1", "--workers", str(a.workers),
            "--out", _rel(d / "lab.nc"), "--quiet", "--json"]


def fit_command(a, t: int) -> list:
    d = a.out / f"truth_{t}"
    return ["demcal", "fit", "--lab", _rel(d / "lab.nc"), "--preset", a.preset,
            *[x for k, (lo, hi) in PB.items() for x in ("--factor", f"{k}:{lo}:{hi}")], "--budget", str(a.budget),
            "--batch", "4", "--workers", str(a.workers), "--out", _rel(d / "fit"), "--json"]


def _lab_design(path: Path, truth: dict) -> None:
    """6 runs at the truth: each run its own packing under ``--packing per_run``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(",".join(["run", *truth]) + "\n"
                    + "".join(",".join([str(r), *map(str, truth.values())]) + "\n" for r in range(LAB_PILES)))


def _run(cmd: list, log: Path) -> None:
    print("$ " + " ".join(shlex.quote(c) for c in cmd), flush=True)
    with open(log, "a") as f:
        subprocess.run(cmd, cwd=ROOT, check=True, stdout=f)


def stage_lab(a, ts):
    for t, truth in enumerate(ts):
        _lab_design(a.out / f"truth_{t}" / "lab_design.csv", truth)
        _run(lab_command(a, t), a.out / f"truth_{t}" / "lab.json")


def stage_fit(a, ts):
    for t in range(len(ts)):
        _run(fit_command(a, t), a.out / f"truth_{t}" / "fit.json")


def stage_grainlearning(a, ts):
    """GrainLearning's filter (:func:`inference.sbc.methods.grainlearning_method`) with the DEM as its piles."""
    from inference.calibration.posterior import hdi
    from inference.fit import read_lab
    from inference.fit.simulator import CampaignSimulator
    from inference.sbc.dem import CampaignPiles, DemBox
    from inference.sbc.methods import grainlearning_method
    from jaxdem.campaigns.dask import local_client
    from jaxdem.campaigns.store import write_atomic
    from surrogate.coding import Factor

    factors = [Factor(k, lo, hi) for k, (lo, hi) in PB.items()]
    lower, upper = np.array([f.low for f in factors]), np.array([f.high for f in factors])
    with local_client(a.workers) as client:
        for t in range(len(ts)):
            d = a.out / f"truth_{t}" / "grainlearning"
            if (d / "result.json").exists():
                continue
            lab = read_lab(a.out / f"truth_{t}" / "lab.nc")
            box = DemBox(tuple(PB), lower, upper, tuple(lab.observables))
            d.mkdir(parents=True, exist_ok=True)
            sim = CampaignSimulator(d / "runs.nc", factors, {}, preset=a.preset, options={"measure_image": True},
                                    seed=1, client=client, workers=a.workers, quiet=False)
            method = grainlearning_method(num_samples=a.gl_samples, num_iter=a.gl_iterations,
                                          simulator=lambda seed: CampaignPiles(sim, lab.observables))
            res = method(box, lab, a.budget, t, d / "work")
            import xarray as xr

            write_atomic(xr.Dataset({"draws": (("draw", "parameter"), res.draws)},
                                    coords={"parameter": list(PB)}, attrs={"method": "grainlearning 2.0.5"}),
                         d / "draws.nc")
            h = np.array([hdi(res.draws[:, j]) for j in range(len(PB))])
            (d / "result.json").write_text(json.dumps({
                "piles": res.piles, "cpu_hours": res.cpu_hours, "notes": res.notes,
                "parameters": {k: {"median": float(np.median(res.draws[:, j])), "estimate": float(res.estimate[j]),
                                   "hdi_94": h[j].tolist(), "prior_range": list(PB[k])}
                               for j, k in enumerate(PB)}}, indent=1))


def _results(a, t):
    d = a.out / f"truth_{t}"
    out = {}
    if (d / "fit" / "summary.json").exists():
        out["demcal fit"] = json.loads((d / "fit" / "summary.json").read_text())
    if (d / "grainlearning" / "result.json").exists():
        out["GrainLearning"] = json.loads((d / "grainlearning" / "result.json").read_text())
    return out


def stage_report(a, ts) -> str:
    lines = ["# Known truths on the real DEM (issue #38, item 4)", "",
             f"jaxdem `{a.preset}` / `edem` at 2000 seeds; {LAB_PILES} lab piles per truth (`demcal simulate`, "
             f"own packings); truths uniform over the PB box, seed {a.seed} (`truths.json`). Written by "
             "`python studies/dem_truths.py --stage report`; the commands: `--commands`.", "",
             "| truth | method | piles | CPU-h | parameter | truth value | median | 94 % HDI | inside | "
             "error / range | HDI / range |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for t, truth in enumerate(ts):
        for name, s in _results(a, t).items():
            for k, p in s["parameters"].items():
                lo, hi = PB[k]
                h = p["hdi_94"]
                lines.append(f"| {t} | {name} | {s['piles']} | {s['cpu_hours']:.2f} | {k} | {truth[k]:.4g} | "
                             f"{p['median']:.4g} | [{h[0]:.4g}, {h[1]:.4g}] | "
                             f"{'yes' if h[0] <= truth[k] <= h[1] else 'no'} | "
                             f"{abs(p['median'] - truth[k]) / (hi - lo):.3f} | {(h[1] - h[0]) / (hi - lo):.2f} |")
    text = "\n".join(lines) + "\n"
    (a.out / "report.md").write_text(text)
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stage", choices=("lab", "fit", "grainlearning", "report"))
    ap.add_argument("--commands", action="store_true", help="print the lab and fit stages' shell commands")
    ap.add_argument("--truths", type=int, default=2)
    ap.add_argument("--seed", type=int, default=38)
    ap.add_argument("--preset", default="medium")
    ap.add_argument("--budget", type=int, default=60)
    ap.add_argument("--gl-samples", type=int, default=16)
    ap.add_argument("--gl-iterations", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    if a.truths < 1 or a.budget < 1 or a.workers < 1:
        raise SystemExit(f"dem_truths: --truths {a.truths}, --budget {a.budget}, --workers {a.workers}: each must "
                         "be >= 1")
    a.out = a.out.resolve()
    ts = truths(a.truths, a.seed)
    if a.commands:
        for t, truth in enumerate(ts):
            print(" ".join(shlex.quote(c) for c in lab_command(a, t)))
            print(" ".join(shlex.quote(c) for c in fit_command(a, t)))
        return 0
    if a.stage is None:
        raise SystemExit("dem_truths: give --stage lab|fit|grainlearning|report or --commands")
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "truths.json").write_text(json.dumps({"seed": a.seed, "preset": a.preset, "truths": ts}, indent=1))
    if a.stage == "lab":
        stage_lab(a, ts)
    elif a.stage == "fit":
        stage_fit(a, ts)
    elif a.stage == "grainlearning":
        stage_grainlearning(a, ts)
    else:
        print(stage_report(a, ts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
