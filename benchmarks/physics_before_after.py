"""Does a speed-up change the physics?  The same lifted-cylinder runs with this checkout and a baseline
checkout, compared pile by pile and in the mean over packings (a check, not a test).

Both codes run ``demcal simulate --preset P --design D --packing per_run`` on the same ``--packings``
identical parameter sets (the defaults: the paper's optimum), so run i uses packing seed 1000 i in both:
the same initial seeds.  DEM piles are chaotic, so the two codes' piles differ one by one even when the
physics is the same; what must agree is the mean angle, within the replicate scatter.  Reported: mean,
s.d. and the difference of the means with its standard error and Welch's t-test, the paired
difference (same packing) with its two one-sided tests against +-``--margin`` deg at 90 % confidence
(equivalent when the 90 % CI of the mean paired difference lies inside the margin), for the
geometric, image and silhouette angles; how many piles are bit for bit the same (final sphere
centres); and the wall time of each code.  ``--side-by-side``: both codes at once, each pinned to its
own core with a single-threaded XLA (the timings are then measured side by side, under the same
load).  Stores are resumable (``--out``).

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


def _command(tree: Path, preset: str, design: Path, out: Path, batch: int, core=None):
    """``demcal simulate`` of the checkout ``tree`` (its own code on PYTHONPATH): (argv, env)."""
    env = dict(os.environ, PYTHONPATH=str(tree), JAXDEM_COMPILATION_CACHE="off")
    if core is not None:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from pinned import single_thread_env

        env.update(single_thread_env())
    cmd = [sys.executable, "-m", "inference.cli", "simulate", "--preset", preset, "--design", str(design),
           "--packing", "per_run", "--batch-size", str(batch), "--out", str(out), "--quiet", "--json"]
    if core is not None:
        cmd = ["taskset", "-c", str(core)] + cmd
    return cmd, env


def simulate(tree: Path, preset: str, design: Path, out: Path, batch: int) -> float:
    """Run ``demcal simulate`` of the checkout ``tree``; wall seconds."""
    cmd, env = _command(tree, preset, design, out, batch)
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def simulate_side_by_side(trees: dict, preset: str, design: Path, stores: dict, batch: int) -> dict:
    """Both checkouts at once, each pinned to its own core (single-threaded XLA); wall seconds of each."""
    procs, t0, wall = {}, time.perf_counter(), {}
    for core, (name, tree) in enumerate(trees.items()):
        cmd, env = _command(tree, preset, design, stores[name], batch, core=core % (os.cpu_count() or 1))
        procs[name] = subprocess.Popen(cmd, cwd=tree, env=env, stdout=subprocess.DEVNULL)
    while len(wall) < len(procs):
        for name, p in procs.items():
            if name not in wall and p.poll() is not None:
                if p.returncode != 0:
                    raise SystemExit(f"{name}: demcal simulate exited with {p.returncode}")
                wall[name] = time.perf_counter() - t0
        time.sleep(0.5)
    return wall


def paired(a: np.ndarray, b: np.ndarray, margin: float) -> dict:
    """Paired difference a - b (same packing): mean, s.e., 90 % CI and the TOST verdict against +-margin."""
    from scipy.stats import t as student

    d = (a - b)[np.isfinite(a) & np.isfinite(b)]
    n = d.size
    se = float(d.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    q = float(student.ppf(0.95, n - 1)) if n > 1 else float("nan")
    lo, hi = float(d.mean() - q * se), float(d.mean() + q * se)
    return {"paired_mean": float(d.mean()), "paired_se": se, "paired_ci90": [lo, hi], "margin": margin,
            "equivalent": bool(n > 1 and lo > -margin and hi < margin), "n_pairs": int(n)}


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
    ap.add_argument("--margin", type=float, default=1.0, help="equivalence margin of the paired TOST (deg)")
    ap.add_argument("--side-by-side", action="store_true",
                    help="run both codes at once, each pinned to one core (single-threaded XLA)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if not (a.baseline / "jaxdem").is_dir():
        raise SystemExit(f"--baseline {a.baseline}: no jaxdem/ in it (give a checkout of this project)")
    if a.packings < 2:
        raise SystemExit(f"--packings={a.packings} is out of range: allowed >= 2")
    a.out.mkdir(parents=True, exist_ok=True)
    design = a.out / f"design_{a.packings}.csv"
    design.write_text("run,friction_pp\n" + "".join(f"{i},0.424\n" for i in range(a.packings)))
    trees = {"before": a.baseline.resolve(), "after": ROOT}
    stores = {name: a.out / f"{a.preset}_{name}_{a.packings}.nc" for name in trees}
    if a.side_by_side:
        wall = simulate_side_by_side(trees, a.preset, design, stores, a.batch)
    else:
        wall = {name: simulate(tree, a.preset, design, stores[name], a.batch) for name, tree in trees.items()}
    with xr.open_dataset(stores["after"]) as after, xr.open_dataset(stores["before"]) as before:
        res = {k: dict(compare(after[k].values.ravel(), before[k].values.ravel()),
                       **paired(after[k].values.ravel(), before[k].values.ravel(), a.margin)) for k in ANGLES}
        if "final_sphere_position" in after and "final_sphere_position" in before:
            pa, pb = after["final_sphere_position"].values, before["final_sphere_position"].values
            same = np.all(pa == pb, axis=(-2, -1)).ravel()
            res["identical_piles"] = [int(same.sum()), int(same.size)]
            res["max_position_difference_m"] = float(np.nanmax(np.abs(pa - pb)))
        res["piles"] = {k: {"after": np.round(after[k].values.ravel(), 2).tolist(),
                            "before": np.round(before[k].values.ravel(), 2).tolist()} for k in ANGLES}
        res["batch_wall_seconds"] = {"after": float(after["wall_seconds"].sum()),
                                     "before": float(before["wall_seconds"].sum())}
        res["speedup"] = res["batch_wall_seconds"]["before"] / res["batch_wall_seconds"]["after"]
        res["side_by_side"] = bool(a.side_by_side)
    res["command_wall_seconds"] = wall  # 0 for a store that was already complete (resumed)
    for k in ANGLES:
        r = res[k]
        print(f"{k:26s} after {r['after_mean']:.2f} +- {r['after_sd']:.2f}  before {r['before_mean']:.2f} +- "
              f"{r['before_sd']:.2f}  difference {r['difference']:+.2f} +- {r['difference_se']:.2f} deg "
              f"(Welch p = {r['welch_p']:.2f}, n = {r['n']}); paired {r['paired_mean']:+.2f}, 90 % CI "
              f"[{r['paired_ci90'][0]:+.2f}, {r['paired_ci90'][1]:+.2f}]: "
              f"{'equivalent' if r['equivalent'] else 'NOT shown equivalent'} within +-{r['margin']:g} deg")
    if "identical_piles" in res:
        print(f"bit-identical piles: {res['identical_piles'][0]} of {res['identical_piles'][1]} (largest position "
              f"difference {res['max_position_difference_m']:.3g} m)")
    print(f"simulation wall seconds (stores): after {res['batch_wall_seconds']['after']:.0f}, before "
          f"{res['batch_wall_seconds']['before']:.0f} (before / after {res['speedup']:.2f}x"
          f"{', side by side, one core each' if a.side_by_side else ''})")
    if a.json:
        print(json.dumps(res))


if __name__ == "__main__":
    main()
