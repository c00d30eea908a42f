"""Speed of the lifted-cylinder repose test (a benchmark, not a test): wall seconds per repose angle.

Full mode (default): the whole scenario (packing, compile, settle, lift, rest, measurement) for a batch
of parameter sets, run as ``P x B`` = P processes at once, each simulating a batch of B runs (so
``1x8`` is one process with a batch of 8 using the machine as XLA likes, ``2x4`` two processes of 4,
each pinned to its share of the cores with a single-threaded XLA; ``2x4/1``: the same, each process
simulating its 4 runs one pile at a time, ``copies_per_program=1``; ``2x4/all``: its 4 runs as one vmapped
program, ``copies_per_program=None``; ``2x4`` without a suffix: the library's default, ``"auto"``, which
since 2026-12-18 night is one pile at a time on a CPU for piles of >= 1000 seeds (``medium``, ``paper``) and
the whole batch otherwise; before that, a plain ``PxB`` was always the vmapped batch, so older ``medium``
results labelled ``2x2`` are today's ``2x2/all``).  Per-angle wall time = wall time
until the last process finished / angles.  Every mode is repeated ``--repeats`` times in this one
invocation, alternating, and the median is reported.  The runs are the same in every mode: friction_pp
from 0.30 to 0.60 over the batch, the rest at the defaults, one packing per run (``per_run``), so the
angles of two modes are the same piles (same seeds), up to the chaos of a different batch composition.

Window mode (``--window S``): only ``S`` simulated seconds of plain stepping after compilation,
extrapolated to the preset's total simulated time (quick, for the step rate).

    python benchmarks/lifted_cylinder.py [--preset reduced] [--batch 8] [--modes 1x8 2x4 2x4/1] [--repeats 2]
        [--compile-cache warm|cold] [--json]
    python benchmarks/lifted_cylinder.py --window 0.01 --batches 1 4 8
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from pinned import core_share, single_thread_env  # noqa: E402


def _single_thread_env(cores):
    env = single_thread_env()
    env["JAXDEM_BENCH_CORES"] = ",".join(str(c) for c in cores)
    return env


def child(preset: str, runs: list[int], batch_total: int, out: str, copies: str | None = None):
    """One process: simulate the runs ``runs`` (of a batch of ``batch_total``; ``copies`` piles per program)
    and write timings."""
    cores = os.environ.get("JAXDEM_BENCH_CORES")
    if cores:
        os.sched_setaffinity(0, {int(c) for c in cores.split(",")})
    t0 = time.perf_counter()
    from jaxdem.campaigns.compile_cache import enable_compilation_cache
    from jaxdem.scenarios.lifted_cylinder import simulate_repose

    if os.environ.get("JAXDEM_BENCH_CACHE") == "warm":
        enable_compilation_cache()
    mu = np.linspace(0.3, 0.6, batch_total)[runs]
    t1 = time.perf_counter()
    ds = simulate_repose({"friction_pp": mu}, preset=preset, run_ids=np.asarray(runs), packing="per_run",
                         progress=False, copies_per_program=_copies_argument(copies))
    t2 = time.perf_counter()
    res = {"runs": runs, "import_s": t1 - t0, "simulate_repose_s": t2 - t1,
           "sphere_steps": int(ds.attrs["sphere_steps"]),
           "simulated_time_s": float(ds["simulated_time"].max()), "dt": float(ds.attrs["dt"]),
           "repose_angle": ds["repose_angle"].values.ravel().tolist(),
           "repose_angle_image": ds["repose_angle_image"].values.ravel().tolist(),
           "at_rest": ds["at_rest"].values.ravel().tolist(),
           "copies_per_program": int(ds.attrs.get("copies_per_program", len(runs)))}
    Path(out).write_text(json.dumps(res))


def _copies_argument(copies: str | None):
    """``simulate_repose``'s ``copies_per_program`` for a mode's suffix: none -> the default ``"auto"``,
    ``all`` -> None (the whole batch in one program), K -> K."""
    if copies is None:
        return "auto"
    return None if copies == "all" else int(copies)


def run_mode(preset: str, n_proc: int, batch_total: int, cache: str, copies: str | None = None) -> dict:
    """All ``batch_total`` runs split over ``n_proc`` concurrent processes (``copies`` piles per program);
    wall time to the last one."""
    runs = np.array_split(np.arange(batch_total), n_proc)
    with tempfile.TemporaryDirectory() as tmp:
        procs = []
        t0 = time.perf_counter()
        for k, rr in enumerate(runs):
            env = _single_thread_env(core_share(k, n_proc)) if n_proc > 1 else dict(os.environ)
            env["JAXDEM_BENCH_CACHE"] = cache
            out = os.path.join(tmp, f"p{k}.json")
            cmd = [sys.executable, str(Path(__file__)), "--child", "--preset", preset, "--batch", str(batch_total),
                   "--runs", ",".join(str(int(r)) for r in rr), "--child-out", out]
            cmd += ["--copies", str(copies)] if copies else []
            procs.append((subprocess.Popen(cmd, env=env), out))
        for p, _ in procs:
            if p.wait() != 0:
                raise RuntimeError(f"benchmark process failed with exit code {p.returncode}")
        wall = time.perf_counter() - t0
        parts = [json.loads(Path(o).read_text()) for _, o in procs]
    angles = [a for part in parts for a in part["repose_angle"]]
    mode = f"{n_proc}x{batch_total // n_proc}" + (f"/{copies}" if copies else "")
    return {"mode": mode, "wall_s": wall, "seconds_per_angle": wall / batch_total,
            "sphere_steps_per_s": sum(p["sphere_steps"] for p in parts) / wall,
            "process_seconds": [round(p["import_s"] + p["simulate_repose_s"], 1) for p in parts],
            "simulated_time_s": [p["simulated_time_s"] for p in parts], "repose_angle": angles,
            "repose_angle_image": [a for part in parts for a in part["repose_angle_image"]],
            "at_rest": [a for part in parts for a in part["at_rest"]],
            "copies_per_program": [p["copies_per_program"] for p in parts]}


def window_benchmark(preset: str, batch: int, window: float, total_time: float | None):
    import jax

    from jaxdem.scenarios.lifted_cylinder.config import get_preset
    from jaxdem.scenarios.lifted_cylinder import simulate_repose

    cfg = get_preset(preset)
    mu = np.linspace(0.3, 0.6, batch)
    t0 = time.perf_counter()
    # a full setup + 1 chunk to compile, then a timed window of plain stepping
    ds, (sim, state, params) = simulate_repose(
        {"friction_pp": mu}, preset=cfg.replace(settle_time=cfg.chunk_steps * 1e-9, rest_time=1e-9, lift_speed=1e3),
        progress=False, measure_image=False, return_state=True)
    t_setup = time.perf_counter() - t0
    dt = sim.config.dt
    n = max(int(round(window / dt)), 1)
    state = sim.run(state, params, n_steps=min(n, cfg.chunk_steps), chunk=cfg.chunk_steps)  # warm
    jax.block_until_ready(state.pos)
    t0 = time.perf_counter()
    state = sim.run(state, params, n_steps=n, chunk=cfg.chunk_steps)
    jax.block_until_ready(state.pos)
    wall = time.perf_counter() - t0
    S = int(np.asarray(sim.bodies_np.sphere_radius).shape[-1])
    sps = n * S * batch / wall
    if total_time is None:
        lift = 1.5 * cfg.cylinder_diameter * 1.3 / cfg.lift_speed
        total_time = cfg.settle_time + lift + cfg.rest_time
    per_angle = wall / n * (total_time / dt) / batch
    return {"preset": preset, "batch": batch, "spheres_per_copy": S, "dt": dt, "steps_timed": n,
            "wall_window_s": wall, "sphere_steps_per_s": sps, "assumed_total_sim_time_s": total_time,
            "wall_s_per_repose_angle_est": per_angle, "setup_compile_s": t_setup}


def _versions():
    import jax

    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True,
                              text=True).stdout.strip()
    except OSError:
        head = "?"
    return {"jax": jax.__version__, "device": str(jax.devices()[0]), "git": head, "cores": len(os.sched_getaffinity(0))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="reduced")
    ap.add_argument("--batch", type=int, default=8, help="runs (angles) per mode (default 8)")
    ap.add_argument("--modes", nargs="+", default=["1x8", "2x4"], help="PxB: P processes of B runs (P*B = --batch)")
    ap.add_argument("--repeats", type=int, default=2, help="repeats of each mode, alternating (default 2)")
    ap.add_argument("--compile-cache", choices=["warm", "cold"], default="cold",
                    help="cold: every process compiles (a fresh machine); warm: jaxdem's persistent cache, filled "
                         "by a first unreported pass")
    ap.add_argument("--window", type=float, default=None, help="window mode: simulated seconds timed per batch")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 4, 8], help="window mode: batch sizes")
    ap.add_argument("--total-time", type=float, default=None, help="window mode: simulated seconds of one run")
    ap.add_argument("--json", action="store_true", help="last line: one JSON object with all results")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--runs", default="", help=argparse.SUPPRESS)
    ap.add_argument("--child-out", default="", help=argparse.SUPPRESS)
    ap.add_argument("--copies", default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        return child(a.preset, [int(r) for r in a.runs.split(",")], a.batch, a.child_out, a.copies)
    if a.window is not None:
        rows = [window_benchmark(a.preset, b, a.window, a.total_time) for b in a.batches]
        for r in rows:
            print(f"{a.preset} batch {r['batch']:3d}: {r['sphere_steps_per_s']:.3g} sphere-steps/s, est. "
                  f"{r['wall_s_per_repose_angle_est']:7.1f} s per repose angle", flush=True)
        if a.json:
            print(json.dumps({"results": rows, "versions": _versions()}))
        return
    modes = []
    for m in a.modes:
        try:
            pb, _, k = m.lower().partition("/")
            p, b = (int(v) for v in pb.split("x"))
            k = (k if k == "all" else str(int(k))) if k else None
        except ValueError:
            raise SystemExit(f"mode {m!r} is not PxB, PxB/K or PxB/all (e.g. 2x4, 2x4/1, 2x4/all)") from None
        if p * b != a.batch or p < 1 or (k not in (None, "all") and int(k) < 1):
            raise SystemExit(f"mode {m!r}: P x B must equal --batch={a.batch} and K >= 1")
        modes.append((p, k))
    if a.compile_cache == "warm":
        for p, k in sorted(set(modes), key=str):
            run_mode(a.preset, p, a.batch, "warm", k)  # fills the cache (not reported)
    results = {m: [] for m in a.modes}
    for _ in range(a.repeats):
        for m, (p, k) in zip(a.modes, modes):
            r = run_mode(a.preset, p, a.batch, a.compile_cache, k)
            results[m].append(r)
            print(f"{a.preset} {r['mode']}: {r['wall_s']:7.1f} s wall, {r['seconds_per_angle']:6.1f} s per angle, "
                  f"{r['sphere_steps_per_s']:.3g} sphere-steps/s, processes {r['process_seconds']} s, angles "
                  f"{np.round(r['repose_angle'], 1).tolist()}", flush=True)
    summary = {m: {"median_seconds_per_angle": float(np.median([r["seconds_per_angle"] for r in rs])),
                   "seconds_per_angle": [r["seconds_per_angle"] for r in rs]} for m, rs in results.items()}
    for m, s in summary.items():
        print(f"{a.preset} {m}: median {s['median_seconds_per_angle']:.1f} s per angle over {a.repeats} repeats "
              f"(compile cache {a.compile_cache})")
    if a.json:
        print(json.dumps({"preset": a.preset, "batch": a.batch, "compile_cache": a.compile_cache, "summary": summary,
                          "runs": results, "versions": _versions()}))


if __name__ == "__main__":
    main()
