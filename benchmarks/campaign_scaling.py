"""Campaigns on Dask: angles per hour with 1 and 2 workers, and Dask's own overhead (a benchmark, not a test).

Part ``reduced`` (the issue's measurement; ~1 h on the 2-core machine, run it on an idle machine):
a 16-run ``reduced`` design (friction_pp x rolling_friction_pp, 1 replicate, batches of 8) run as a
campaign on an embedded LocalCluster of 1 worker (both cores) and of 2 workers (one core each), each
with plain JAX and with a forced 2-device JAX (``XLA_FLAGS=--xla_force_host_platform_device_count=2``:
one worker per device).  Wall time from the call (cluster start, compilation, simulation, store
writes) -> repose angles per hour; the stores are compared with the first one bit for bit.

Part ``tiny``: Dask's overhead, seconds per batch beyond the simulation, on a ``tiny`` design
(batches of 1 run).  The same design runs (after a warm-up batch that compiles) in this process
without Dask and on an already started 1-worker LocalCluster; overhead per batch = (wall with Dask -
wall without) / batches, and = (wall with Dask - the worker's seconds inside the batches) / batches;
the cluster start is reported separately.

    python benchmarks/campaign_scaling.py --parts tiny            # a few minutes
    python benchmarks/campaign_scaling.py --parts reduced --json  # ~1 h, idle machine
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _design(n: int) -> dict:
    """n runs: friction_pp x rolling_friction_pp on a grid inside the Box-Behnken box."""
    k = int(np.ceil(np.sqrt(n)))
    mu, mr = np.meshgrid(np.linspace(0.36, 0.48, k), np.linspace(0.074, 0.122, k))
    return {"run": np.arange(n), "friction_pp": mu.ravel()[:n], "rolling_friction_pp": mr.ravel()[:n]}


def _angles(path):
    import xarray as xr

    with xr.open_dataset(path) as ds:
        return {k: ds[k].values.copy() for k in ("run", "packing_seed", "repose_angle", "final_sphere_position")}


def _same(a, b) -> bool:
    return all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)


def _code_hash() -> str:
    """Hash of jaxdem's sources: worker processes import the code when they start, so an edit during the
    benchmark makes the stores differ for that reason alone (reported)."""
    import hashlib

    h = hashlib.sha256()
    for f in sorted(Path(__file__).resolve().parents[1].glob("jaxdem/*.py")):
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


def reduced_part(runs: int, batch: int, out: Path) -> list[dict]:
    """1 vs 2 workers, plain and forced 2-device JAX, on the reduced preset."""
    from jaxdem.campaigns.dask import usable_cores
    from jaxdem.campaigns.run import run_repose_campaign

    rows, ref = [], None
    xla0 = os.environ.get("XLA_FLAGS")
    for devices in (1, 2):
        for workers in (1, 2):
            flags = (xla0 or "") + (" --xla_force_host_platform_device_count=2" if devices == 2 else "")
            os.environ["XLA_FLAGS"] = flags.strip()  # inherited by the worker processes only (no JAX here)
            store = out / f"reduced_w{workers}_d{devices}.nc"
            store.unlink(missing_ok=True)
            t0 = time.perf_counter()
            ds = run_repose_campaign(_design(runs), store, preset="reduced", replicates=1, batch_size=batch,
                                     client="local", workers=workers)
            wall = time.perf_counter() - t0
            st = json.loads(ds.attrs["campaign_status"])
            got = _angles(store)
            ref = ref or got
            rows.append({"part": "reduced", "workers": workers, "jax_devices": devices, "cores": len(usable_cores()),
                         "runs": runs, "batch_size": batch, "wall_s": round(wall, 1),
                         "angles_per_hour": round(runs / wall * 3600, 2),
                         "worker_seconds": {w: v["seconds"] for w, v in st["workers"].items()},
                         "devices_used": sorted({str(v["device"]) for v in st["workers"].values()}),
                         "store_identical_to_first": _same(ref, got)})
            print(_fmt(rows[-1]), flush=True)
    if xla0 is None:
        os.environ.pop("XLA_FLAGS", None)
    else:
        os.environ["XLA_FLAGS"] = xla0
    base = next(r for r in rows if r["workers"] == 1 and r["jax_devices"] == 1)["angles_per_hour"]
    for r in rows:
        r["speedup_vs_1_worker"] = round(r["angles_per_hour"] / base, 3)
    return rows


def tiny_part(runs: int, out: Path) -> dict:
    """Seconds per batch that Dask adds (batches of 1 tiny run)."""
    from distributed import Client

    from jaxdem.campaigns.dask import local_cluster
    from jaxdem.campaigns.run import run_repose_campaign

    kw = dict(preset="tiny", replicates=1, batch_size=1, quiet=True)
    d = _design(runs)
    warm = {k: v[:1] for k, v in d.items()}
    # without Dask, in this process (warm-up campaign compiles)
    run_repose_campaign(warm, out / "tiny_warm_serial.nc", **kw)
    t0 = time.perf_counter()
    run_repose_campaign(d, out / "tiny_serial.nc", **kw)
    wall_serial = time.perf_counter() - t0
    # on a started 1-worker cluster (warm-up campaign compiles in the worker)
    t0 = time.perf_counter()
    cluster, _ = local_cluster(1)
    client = Client(cluster)
    t_start = time.perf_counter() - t0
    try:
        run_repose_campaign(warm, out / "tiny_warm_dask.nc", client=client, **kw)
        t0 = time.perf_counter()
        ds = run_repose_campaign(d, out / "tiny_dask.nc", client=client, **kw)
        wall_dask = time.perf_counter() - t0
    finally:
        client.close()
        cluster.close()
    st = json.loads(ds.attrs["campaign_status"])
    inside = sum(v["seconds"] for v in st["workers"].values())
    return {"part": "tiny", "runs": runs, "batches": runs, "cluster_start_s": round(t_start, 2),
            "wall_serial_s": round(wall_serial, 2), "wall_dask_s": round(wall_dask, 2),
            "worker_seconds_in_batches": round(inside, 2),
            "overhead_s_per_batch_vs_serial": round((wall_dask - wall_serial) / runs, 3),
            "overhead_s_per_batch_beyond_simulation": round((wall_dask - inside) / runs, 3),
            "store_identical": _same(_angles(out / "tiny_serial.nc"), _angles(out / "tiny_dask.nc"))}


def _fmt(r: dict) -> str:
    if r["part"] == "reduced":
        return (f"reduced: {r['workers']} worker(s), {r['jax_devices']} JAX device(s), {r['cores']} cores: "
                f"{r['runs']} runs in {r['wall_s']:.0f} s = {r['angles_per_hour']:.1f} angles/h "
                f"(devices {r['devices_used']}, store identical to the first: {r['store_identical_to_first']})")
    return (f"tiny: {r['batches']} batches; cluster start {r['cluster_start_s']:.1f} s; without Dask "
            f"{r['wall_serial_s']:.1f} s, with Dask {r['wall_dask_s']:.1f} s (worker inside batches "
            f"{r['worker_seconds_in_batches']:.1f} s): overhead {r['overhead_s_per_batch_vs_serial']:+.3f} s/batch vs "
            f"serial, {r['overhead_s_per_batch_beyond_simulation']:.3f} s/batch beyond the simulation; "
            f"store identical: {r['store_identical']}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", nargs="+", default=["tiny", "reduced"], choices=["tiny", "reduced"])
    ap.add_argument("--runs", type=int, default=16, help="runs of the reduced design (default 16)")
    ap.add_argument("--batch-size", type=int, default=8, help="runs per batch, reduced part (default 8)")
    ap.add_argument("--tiny-runs", type=int, default=6, help="runs (= batches) of the tiny design (default 6)")
    ap.add_argument("--out", default=None, help="folder for the stores (default: a temporary folder)")
    ap.add_argument("--json", action="store_true", help="also print one JSON line with every figure")
    args = ap.parse_args(argv)
    for name, v, lo in (("--runs", args.runs, 2), ("--batch-size", args.batch_size, 1),
                        ("--tiny-runs", args.tiny_runs, 2)):
        if v < lo:
            print(f"error: {name} {v} is out of range: allowed >= {lo}", file=sys.stderr)
            return 2
    out = Path(args.out or tempfile.mkdtemp(prefix="campaign-scaling-"))
    out.mkdir(parents=True, exist_ok=True)
    result = {"cpu_count": os.cpu_count(), "usable_cores": len(os.sched_getaffinity(0)), "code": _code_hash()}
    if "tiny" in args.parts:
        result["tiny"] = tiny_part(args.tiny_runs, out)
        print(_fmt(result["tiny"]), flush=True)
    if "reduced" in args.parts:
        result["reduced"] = reduced_part(args.runs, args.batch_size, out)
        for r in result["reduced"]:
            print(f"  {r['workers']} worker(s) x {r['jax_devices']} device(s): {r['speedup_vs_1_worker']:.2f}x "
                  "one worker's angles per hour")
    result["code_changed_during_run"] = _code_hash() != result["code"]
    if result["code_changed_during_run"]:
        print("WARNING: jaxdem's sources changed during the benchmark: stores may differ for that reason")
    if args.json:
        print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
