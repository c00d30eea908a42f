"""Does a speed-up change the physics?  The same lifted-cylinder runs with this checkout and a baseline
checkout, compared pile by pile and in the mean over packings (a check, not a test).

Both codes run ``demcal simulate --preset P --design D --packing per_run`` on the same ``--packings``
identical parameter sets (the defaults: the paper's optimum), so run i uses packing seed 1000 i in both:
the same initial seeds.  DEM piles are chaotic, so the two codes' piles differ one by one even when the
physics is the same; what must agree is the mean angle, within the replicate scatter.  Reported: mean,
s.d. and the difference of the means with its standard error and Welch's t-test, for the geometric,
image and silhouette angles, and the wall time of each code.  Stores are resumable (``--out``).

    git worktree add /tmp/baseline <commit>     # or: git archive <commit> | tar -x -C /tmp/baseline
    python benchmarks/physics_before_after.py --baseline /tmp/baseline [--preset reduced] [--packings 6] [--json]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ANGLES = ("repose_angle", "repose_angle_image", "repose_angle_silhouette")


def simulate(tree: Path, preset: str, design: Path, out: Path, batch: int) -> float:
    """Run ``demcal simulate`` of the checkout ``tree`` (its own code on PYTHONPATH); wall seconds."""
    env = dict(os.environ, PYTHONPATH=str(tree), JAXDEM_COMPILATION_CACHE="off")
    cmd = [sys.executable, "-m", "inference.cli", "simulate", "--preset", preset, "--design", str(design),
           "--packing", "per_run", "--batch-size", str(batch), "--out", str(out), "--quiet", "--json"]
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def compare(a: np.ndarray, b: np.ndarray) -> dict:
    from scipy.stats import ttest_ind

    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    se = float(np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size))
    return {"after_mean": float(a.mean()), "after_sd": float(a.std(ddof=1)), "before_mean": float(b.mean()),
            "before_sd": float(b.std(ddof=1)), "difference": float(a.mean() - b.mean()), "difference_se": se,
            "welch_p": float(ttest_ind(a, b, equal_var=False).pvalue), "n": [int(a.size), int(b.size)]}


def main(argv=None):
    import xarray as xr

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", required=True, type=Path, help="checkout of the code before the change")
    ap.add_argument("--preset", default="reduced")
    ap.add_argument("--packings", type=int, default=6, help="packings (runs) per code (default 6)")
    ap.add_argument("--batch", type=int, default=6, help="runs simulated together (default 6)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "physics_before_after")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if not (a.baseline / "jaxdem").is_dir():
        raise SystemExit(f"--baseline {a.baseline}: no jaxdem/ in it (give a checkout of this project)")
    if a.packings < 2:
        raise SystemExit(f"--packings={a.packings} is out of range: allowed >= 2")
    a.out.mkdir(parents=True, exist_ok=True)
    design = a.out / f"design_{a.packings}.csv"
    design.write_text("run,friction_pp\n" + "".join(f"{i},0.424\n" for i in range(a.packings)))
    wall = {}
    for name, tree in (("before", a.baseline.resolve()), ("after", ROOT)):
        store = a.out / f"{a.preset}_{name}.nc"
        wall[name] = simulate(tree, a.preset, design, store, a.batch)
    with (xr.open_dataset(a.out / f"{a.preset}_after.nc") as after,
          xr.open_dataset(a.out / f"{a.preset}_before.nc") as before):
        res = {k: compare(after[k].values.ravel(), before[k].values.ravel()) for k in ANGLES}
        res["piles"] = {k: {"after": np.round(after[k].values.ravel(), 2).tolist(),
                            "before": np.round(before[k].values.ravel(), 2).tolist()} for k in ANGLES}
        res["batch_wall_seconds"] = {"after": float(after["wall_seconds"].sum()),
                                     "before": float(before["wall_seconds"].sum())}
    res["command_wall_seconds"] = wall  # 0 for a store that was already complete (resumed)
    for k in ANGLES:
        r = res[k]
        print(f"{k:26s} after {r['after_mean']:.2f} +- {r['after_sd']:.2f}  before {r['before_mean']:.2f} +- "
              f"{r['before_sd']:.2f}  difference {r['difference']:+.2f} +- {r['difference_se']:.2f} deg "
              f"(Welch p = {r['welch_p']:.2f}, n = {r['n']})")
    print(f"simulation wall seconds (stores): after {res['batch_wall_seconds']['after']:.0f}, before "
          f"{res['batch_wall_seconds']['before']:.0f}")
    if a.json:
        print(json.dumps(res))


if __name__ == "__main__":
    main()
