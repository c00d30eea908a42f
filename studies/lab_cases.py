"""The blind lab cases (issue #37, item 3): each case's calibrations, run with ``demcal fit`` into
``studies/results/lab_cases/<case>/<calibration>/``, collected into ``<case>/summary.json`` (the fit contract of
each, as a list under ``"calibrations"``) and ``<case>/report.md``.

    python studies/lab_cases.py --commands            # the demcal fit command of every calibration
    python studies/lab_cases.py                       # collect what has finished (simulates nothing)

The calibrations (the lab piles in ``../shared/lab/<case>/lab_piles.csv``; the three frictions in the paper's PB
ranges; every other parameter at the defaults, which are the lab's stated fixed values):
- ``blind_A/jaxdem``: made by jaxdem (``medium``, ``edem``), calibrated with jaxdem (``medium``, ``edem``).
- ``blind_B/jaxdem``: made by LIGGGHTS 3.8 (``cdt``), calibrated with jaxdem ``rolling_model=cdt_notorsion``
  (the jaxdem model that matches LIGGGHTS's cdt torque by torque, #35) and a model-discrepancy s.d. per
  observable: the largest jaxdem-LIGGGHTS difference of the 2000-seed pile-scale study (friction_pp low and high,
  6 packings each; ``studies/results/pile_scale/stats.csv``, ``fill.csv``), rounded up.
- ``blind_B/liggghts``: made by LIGGGHTS, calibrated with LIGGGHTS in the loop (``--engine liggghts``, ``cdt``).
The truths are not known here: only the posterior's widths against the PB ranges can be judged.
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "studies" / "results" / "lab_cases"
LAB = ROOT.parent / "shared" / "lab"
FACTORS = ["friction_pw:0.28:0.38", "friction_pp:0.30:0.60", "rolling_friction_pp:0.05:0.17"]
#: jaxdem (cdt_notorsion) against LIGGGHTS (cdt) at 2000 seeds, largest |difference| of the pile-scale study's two
#: compared settings (friction_pp low / high; angles 0.94 / 0.71 / 1.39 deg, bulk density 0.86 kg m-3, pile height
#: 4.1e-5 m, base radius 3.1e-4 m, fill height 1.8e-4 m), rounded up; jaxdem then had `cdt` with its torsional part
DISCREPANCY_B = {"repose_angle": 1.0, "repose_angle_image": 1.0, "repose_angle_silhouette": 1.4,
                 "bulk_density": 1.0, "pile_height": 1e-4, "pile_base_radius": 5e-4, "fill_height": 2e-4}
CALIBRATIONS = {
    ("blind_A", "jaxdem"): [],
    ("blind_B", "jaxdem"): ["--config", "rolling_model=cdt_notorsion",
                            *[a for q, v in DISCREPANCY_B.items() for a in ("--discrepancy", f"{q}={v:g}")]],
    ("blind_B", "liggghts"): ["--engine", "liggghts", "--config", "rolling_model=cdt"],
}


def command(case: str, name: str, budget: int = 60, batch: int = 4, workers: int = 2) -> list:
    """The ``demcal fit`` command line of one calibration."""
    return ["demcal", "fit", "--lab", os.path.relpath(LAB / case / "lab_piles.csv", ROOT), "--preset", "medium",
            *[a for f in FACTORS for a in ("--factor", f)], *CALIBRATIONS[(case, name)], "--budget", str(budget),
            "--batch", str(batch), "--workers", str(workers),
            "--out", os.path.relpath(RESULTS / case / name, ROOT), "--json"]


def collect(case: str) -> dict | None:
    """``<case>/summary.json`` and ``report.md`` from the finished calibrations of ``case``."""
    cals = []
    for (c, name) in CALIBRATIONS:
        p = RESULTS / c / name / "summary.json"
        if c == case and p.exists():
            s = json.loads(p.read_text())
            s["calibration"] = name
            s["command"] = " ".join(shlex.quote(a) for a in command(case, name))
            cals.append(s)
    if not cals:
        return None
    out = {"case": case, "lab": str((LAB / case / "lab_piles.csv").relative_to(ROOT.parent)),
           "calibrations": cals,
           "goal": "truth inside every 94 % HDI (not known here), each HDI narrower than half its PB range, "
                   "<= 100 piles at 2000 seeds"}
    (RESULTS / case / "summary.json").write_text(json.dumps(out, indent=1))
    (RESULTS / case / "report.md").write_text(report(case, cals))
    return out


def report(case: str, cals: list) -> str:
    lines = [f"# Blind lab case {case}", "",
             f"Lab: `shared/lab/{case}/lab_piles.csv` (6 piles at 2000 seeds; frictions not given). Written by "
             "`python studies/lab_cases.py` from each calibration's `summary.json`; every calibration's own "
             "report (figures: corner, HDI history, posterior predictive, cost) is linked below.", "",
             "| calibration | engine, config | piles | CPU-h | stopped by | converged | parameter | median | "
             "94 % HDI | HDI / PB range | < half? |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in cals:
        cfg = ", ".join(f"{k}={v}" for k, v in s["config"].items()) or "defaults"
        for j, (n, p) in enumerate(s["parameters"].items()):
            lo, hi = p["hdi_94"]
            r = (hi - lo) / (p["prior_range"][1] - p["prior_range"][0])
            head = (f"[{s['calibration']}]({s['calibration']}/report.md) | {s['engine']}, {cfg} | {s['piles']} | "
                    f"{s['cpu_hours']:.2f} | {s['stopped_by']} | {s['converged']}") if j == 0 else "| | | | |"
            lines.append(f"| {head} | {n} | {p['median']:.4g} | [{lo:.4g}, {hi:.4g}] | {r:.2f} | "
                         f"{'yes' if r < 0.5 else 'no'} |")
    from inference.fit.simulator import FAILED_RUNS

    for s in cals:
        f = RESULTS / case / s["calibration"] / FAILED_RUNS
        failed = s.get("failed_piles") or (json.loads(f.read_text()) if f.exists() else {})
        if failed:
            lines += ["", f"{s['calibration']}: {len(failed)} of its {s['piles']} piles failed and were left out "
                          "(counted against the budget, never measured; `failed_runs.json`):"]
            lines += [f"- run {r}: {why.split('; log ')[0]}" for r, why in failed.items()]
    lines += ["", "Discrepancy s.d. per observable (added to the likelihood; 0 = none):", ""]
    for s in cals:
        d = {q: v for q, v in s["discrepancy"].items() if v}
        lines.append(f"- {s['calibration']}: " + (", ".join(f"{q} {v:g}" for q, v in d.items()) or "none"))
    lines += ["", "Posterior predictive against the lab (mean of the 6 lab piles):", "",
              "| calibration | observable | lab mean | lab s.d. (one pile) | predictive mean | predictive s.d. |",
              "|---|---|---|---|---|---|"]
    for s in cals:
        for q, v in s["posterior_predictive"].items():
            lines.append(f"| {s['calibration']} | {q} | {v['lab_mean']:.4g} | {v['lab_sd_one_pile']:.3g} | "
                         f"{v['mean']:.4g} | {v['sd']:.3g} |")
    lines += ["", "Commands:", ""] + [f"- `{s['command']}`" for s in cals] + [""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--commands", action="store_true", help="print the demcal fit command of every calibration")
    a = ap.parse_args(argv)
    if a.commands:
        for case, name in CALIBRATIONS:
            print(" ".join(shlex.quote(x) for x in command(case, name)))
        return 0
    for case in sorted({c for c, _ in CALIBRATIONS}):
        print(case, "collected" if collect(case) else "nothing finished yet")
    return 0


if __name__ == "__main__":
    sys.exit(main())
