"""The finished blind-lab calibrations' posteriors again, on the same piles, with the likelihood the SBC made honest
(issue #38: the lab s.d. from its own piles widened to the Student-t's 90 % interval, the GPs' length scales
integrated over).  No DEM runs: each calibration's folder is copied to ``<case>/<name>_honest/`` (its piles, plan,
history, failed piles), told it is an integrated-length-scale fit, and its own ``demcal fit`` command resumed
there: the loop finds every pile stored and its stopping rule already met, so it only redoes the posteriors.

    python studies/honest_refit.py          # -> studies/results/lab_cases/honest_refit.md

A fit that is not finished (or whose stopping rule the new posteriors would not meet) would go on simulating: the
script refuses a calibration whose ``summary.json`` is missing, and runs with ``--budget`` the piles it holds.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "studies"))

from lab_cases import CALIBRATIONS, RESULTS, command  # noqa: E402

COPIED = ("runs.nc", "plan.csv", "history.json", "settings.json", "failed_runs.json")


def refit(case: str, name: str) -> dict:
    """The calibration's summary before and after (see the module docstring)."""
    src, dst = RESULTS / case / name, RESULTS / case / f"{name}_honest"
    before = json.loads((src / "summary.json").read_text())
    dst.mkdir(parents=True, exist_ok=True)
    for f in COPIED:
        if (src / f).exists() and not (dst / f).exists():
            shutil.copy2(src / f, dst / f)
    st = json.loads((dst / "settings.json").read_text())
    st["length_scales"] = "integrated"
    (dst / "settings.json").write_text(json.dumps(st, indent=1, sort_keys=True))
    cmd = command(case, name, budget=int(before["piles"]), workers=1)
    cmd[cmd.index("--out") + 1] = str(dst.relative_to(ROOT))
    res = subprocess.run(cmd + ["--quiet"], cwd=ROOT, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"{case}/{name}: {res.stderr.strip().splitlines()[-1]}")
    after = json.loads((dst / "summary.json").read_text())
    if after["piles"] != before["piles"]:
        raise RuntimeError(f"{case}/{name}: the refit simulated piles ({before['piles']} -> {after['piles']})")
    return {"case": case, "calibration": name, "command": " ".join(cmd), "before": before, "after": after}


def table(rows: list) -> str:
    L = ["# The blind-lab calibrations with the honest likelihood (issue #38)", "",
         "Written by `python studies/honest_refit.py`: the same piles, the posteriors recomputed with the lab s.d. "
         "widened to the Student-t's 90 % interval (6 piles: x1.23) and the GPs' length scales integrated over "
         "(the two fixes of `studies/coverage_diagnosis.py`); before = the calibration as committed (plug-in s.d., "
         "fitted length scales). 94 % HDI, width over the PB range.", "",
         "| case | DEM in the loop | parameter | median before | HDI before | width before | median after | "
         "HDI after | width after |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        for n, b in r["before"]["parameters"].items():
            a = r["after"]["parameters"][n]
            rng = b["prior_range"][1] - b["prior_range"][0]
            L.append(f"| {r['case']} | {r['calibration']} | {n} | {b['median']:.3f} | [{b['hdi_94'][0]:.3f}, "
                     f"{b['hdi_94'][1]:.3f}] | {(b['hdi_94'][1] - b['hdi_94'][0]) / rng:.2f} | {a['median']:.3f} | "
                     f"[{a['hdi_94'][0]:.3f}, {a['hdi_94'][1]:.3f}] | {(a['hdi_94'][1] - a['hdi_94'][0]) / rng:.2f} |")
    L += ["", "Sampler converged after: " + ", ".join(f"{r['case']}/{r['calibration']} "
                                                      f"{'yes' if r['after']['sampler_converged'] else 'NO'}"
                                                      for r in rows), ""]
    return "\n".join(L)


def main(argv=None) -> int:
    rows = []
    for case, name in CALIBRATIONS:
        if not (RESULTS / case / name / "summary.json").exists():
            print(f"{case}/{name}: not finished, left out")
            continue
        rows.append(refit(case, name))
        print(f"{case}/{name}: done", flush=True)
    (RESULTS / "honest_refit.md").write_text(table(rows))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
