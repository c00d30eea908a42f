"""Campaigns on Dask (``client=``, ``demcal simulate --workers``): the store is the same whatever the
workers, a killed worker's batch is run again, a killed client resumes, an unstable batch is named
while the others are stored, one worker per (forced CPU) JAX device.

Small on purpose: LocalClusters of at most 2 single-thread workers, a fake simulator for the fault
logic, and a cut-down ``tiny`` DEM (6 seeds, ~13 ms simulated) for the real runs, with a persistent JAX
compilation cache shared by the worker processes so each program is compiled once."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cloudpickle
import numpy as np
import pytest
import xarray as xr

from jaxdem.campaigns.run import run_batches
from jaxdem.campaigns.store import CampaignError
from jaxdem.scenarios.base import SimulationUnstable
from jaxdem.campaigns.dask import device_slot, is_address, worker_cores

cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the fake simulators run in the workers

NAMES = ["friction_pp", "rolling_friction_pp"]
ROOT = Path(__file__).resolve().parents[2]
# the cut-down tiny DEM: machinery, not physics
TINY = dict(n_seeds=6, settle_time=0.004, rest_time=0.004, lift_speed=2.0, chunk_steps=100)
TINY_CLI = [f"--config={k}={v}" for k, v in TINY.items()]


class SlowFakeSim:
    """Sleeps ``delay`` s per batch, leaves a marker file ``<run ids>-<pid>`` when it starts, explodes
    for friction_pp above ``explode_when``; results depend only on the parameters."""

    def __init__(self, marks: Path, delay: float = 0.3, explode_when=None):
        self.marks, self.delay, self.explode_when = str(marks), delay, explode_when

    def __call__(self, batch, progress):
        ids = batch["run"].values.tolist()
        Path(self.marks, f"{'_'.join(map(str, ids))}-{os.getpid()}").touch()
        time.sleep(self.delay)
        mu = batch["friction_pp"].values
        if self.explode_when is not None and np.any(mu > self.explode_when):
            raise SimulationUnstable("NaN in positions", run=int(np.argmax(mu > self.explode_when)), step=777,
                                     time=0.01)
        ang = 20 + 20 * mu[:, None] + np.arange(2)[None, :] * 0.1
        return xr.Dataset({"repose_angle": (("run", "replicate"), ang, {"units": "degree"})},
                          coords={"run": ids, "replicate": np.arange(2)}, attrs={"pid": os.getpid()})


def _design(n=7):
    return {"run": np.arange(10, 10 + n), "friction_pp": np.linspace(0.3, 0.6, n), "rolling_friction_pp": [0.1] * n}


@pytest.fixture(scope="module")
def cluster2():
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        yield client


@pytest.fixture(scope="module")
def jax_cache(tmp_path_factory):
    """Environment for worker processes: a persistent JAX compilation cache (shared by the workers)."""
    cache = str(tmp_path_factory.mktemp("jax-cache"))
    return {"JAX_COMPILATION_CACHE_DIR": cache, "JAXDEM_COMPILATION_CACHE": cache,
            "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0", "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "-1"}


def test_helpers():
    assert worker_cores(2, [0, 1, 2, 3]) == [[0, 1], [2, 3]]
    assert worker_cores(3, [0, 1, 2, 3]) == [[0], [1], [2, 3]]
    assert worker_cores(3, [5]) == [[5], [5], [5]]  # oversubscribed: they share the core
    with pytest.raises(ValueError, match="workers=0"):
        worker_cores(0)
    assert [device_slot(n) for n in (0, "1", "node7-3", "tcp://x")] == [0, 1, 3, 0]
    assert is_address("tcp://10.0.0.1:8786") and is_address("node1:8786") and not is_address("lokal")
    with pytest.raises(ValueError, match="scheduler address"):
        run_batches(_design(), SlowFakeSim("."), "never.nc", allowed=NAMES, quiet=True, client="lokal")


def test_fake_campaign_on_two_workers_equals_serial(tmp_path, cluster2):
    (tmp_path / "m").mkdir()
    serial = run_batches(_design(), SlowFakeSim(tmp_path / "m", 0.0), tmp_path / "serial.nc", batch_size=2,
                          allowed=NAMES, quiet=True)
    assert "campaign_status" in serial.attrs and serial.sizes["run"] == 7
    ds = run_batches(_design(), SlowFakeSim(tmp_path / "m", 0.5), tmp_path / "dask.nc", batch_size=2,
                      allowed=NAMES, quiet=True, client=cluster2)
    status = json.loads(ds.attrs["campaign_status"])
    assert status["batches_done"] == 4 and status["batches_failed"] == 0
    assert sum(w["batches_done"] for w in status["workers"].values()) == 4
    assert len(status["workers"]) == 2  # 4 batches of 0.5 s: both workers took some
    with xr.open_dataset(tmp_path / "serial.nc") as a, xr.open_dataset(tmp_path / "dask.nc") as b:
        assert a["run"].values.tolist() == b["run"].values.tolist() == list(range(10, 17))
        np.testing.assert_array_equal(a["repose_angle"].values, b["repose_angle"].values)
        np.testing.assert_array_equal(a["friction_pp"].values, b["friction_pp"].values)
    # the batches were those of the design order, whatever the worker
    on_workers = [p.name.rsplit("-", 1)[0] for p in (tmp_path / "m").iterdir()
                  if int(p.name.rsplit("-", 1)[1]) != os.getpid()]
    assert sorted(on_workers) == ["10_11", "12_13", "14_15", "16"]


def test_unstable_batch_is_named_and_the_others_are_stored(tmp_path, cluster2):
    (tmp_path / "m").mkdir()
    with pytest.raises(SimulationUnstable, match=r"run 15.*step 777") as err:
        run_batches(_design(), SlowFakeSim(tmp_path / "m", 0.2, explode_when=0.5), tmp_path / "runs.nc",
                     batch_size=2, allowed=NAMES, quiet=True, client=cluster2)
    assert err.value.run == 15 and err.value.step == 777  # runs 15 and 16 explode: the first is raised
    assert any("also failed" in n and "run 16" in n for n in err.value.__notes__)
    with xr.open_dataset(tmp_path / "runs.nc") as kept:
        assert kept["run"].values.tolist() == [10, 11, 12, 13]  # every stable batch finished and stored


def test_scheduler_address_resumes_a_partial_store(tmp_path, cluster2):
    """client='tcp://...' (what --scheduler passes): a store holding the first batches is completed
    with only the missing batches."""
    (tmp_path / "m").mkdir()
    d = _design(6)
    run_batches({k: v[:2] for k, v in d.items()}, SlowFakeSim(tmp_path / "m", 0.0), tmp_path / "runs.nc",
                 batch_size=2, allowed=NAMES, quiet=True)
    addr = cluster2.scheduler.address
    assert addr.startswith("tcp://")
    ds = run_batches(d, SlowFakeSim(tmp_path / "m", 0.0), tmp_path / "runs.nc", batch_size=2, allowed=NAMES,
                      quiet=True, client=addr)
    st = json.loads(ds.attrs["campaign_status"])
    assert (st["batches_done"], st["runs_stored_before"]) == (2, 2)
    assert ds["run"].values.tolist() == list(range(10, 16))
    started = sorted(p.name.rsplit("-", 1)[0] for p in (tmp_path / "m").iterdir())
    assert started == ["10_11", "12_13", "14_15"]  # run 10-11 once (serially), never again


def test_worker_killed_mid_task_is_run_again(tmp_path, cluster2):
    marks = tmp_path / "m"
    marks.mkdir()
    worker_pids = set(cluster2.run(os.getpid).values())
    killed = []

    def killer():  # SIGKILL the worker process running the first batch that starts
        t_end = time.time() + 60
        while time.time() < t_end and not killed:
            for p in marks.iterdir():
                pid = int(p.name.rsplit("-", 1)[1])
                if pid in worker_pids:
                    os.kill(pid, signal.SIGKILL)
                    killed.append((p.name.rsplit("-", 1)[0], pid))
                    return
            time.sleep(0.02)

    th = threading.Thread(target=killer)
    th.start()
    ds = run_batches(_design(5), SlowFakeSim(marks, 1.5), tmp_path / "runs.nc", batch_size=2, allowed=NAMES,
                      quiet=True, client=cluster2)
    th.join()
    assert ds["run"].values.tolist() == list(range(10, 15))
    assert killed, "no worker was killed"
    batch, pid = killed[0]
    starts = [p.name.rsplit("-", 1)[0] for p in marks.iterdir()]
    assert starts.count(batch) == 2  # the killed batch ran again, on another (or the restarted) worker
    with xr.open_dataset(tmp_path / "runs.nc") as kept:
        assert kept["run"].values.tolist() == list(range(10, 15))  # every run exactly once
        np.testing.assert_allclose(kept["repose_angle"].sel(replicate=0), 20 + 20 * np.linspace(0.3, 0.6, 5))
    assert pid not in set(cluster2.run(os.getpid).values())  # the nanny restarted a new process


def test_serial_campaign_also_finishes_the_other_batches(tmp_path):
    (tmp_path / "m").mkdir()
    with pytest.raises(SimulationUnstable, match="run 14"):  # batch [14, 15] fails, [16, 17] still runs
        run_batches({**_design(8), "friction_pp": [0.3, 0.3, 0.3, 0.3, 0.6, 0.3, 0.3, 0.3]},
                     SlowFakeSim(tmp_path / "m", 0.0, explode_when=0.5), tmp_path / "runs.nc", batch_size=2,
                     allowed=NAMES, quiet=True)
    with xr.open_dataset(tmp_path / "runs.nc") as kept:
        assert kept["run"].values.tolist() == [10, 11, 12, 13, 16, 17]
    with pytest.raises(CampaignError, match="workers= needs client='local'"):
        run_batches(_design(), SlowFakeSim(tmp_path / "m"), tmp_path / "x.nc", allowed=NAMES, quiet=True,
                     workers=2)


class DeviceProbeSim:
    """Puts an array on JAX's default device and reports it, the worker slot and the CPU affinity."""

    def __call__(self, batch, progress):
        import jax.numpy as jnp

        time.sleep(1.0)
        ids = batch["run"].values.tolist()
        dev = next(iter(jnp.zeros(3).devices()))
        n = len(ids)
        return xr.Dataset({"device_id": ("run", [dev.id] * n),
                           "slot": ("run", [int(os.environ["JAXDEM_WORKER_SLOT"])] * n),
                           "first_core": ("run", [min(os.sched_getaffinity(0))] * n),
                           "n_cores": ("run", [len(os.sched_getaffinity(0))] * n)}, coords={"run": ids})


def test_local_cluster_one_worker_per_forced_cpu_device_pinned(tmp_path, monkeypatch):
    """client='local' with XLA_FLAGS forcing 2 CPU devices: worker k runs on device k and is pinned to
    its share of this process's cores."""
    from jaxdem.campaigns.dask import usable_cores

    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")  # read by the workers' JAX
    ds = run_batches(_design(4), DeviceProbeSim(), tmp_path / "runs.nc", batch_size=1, allowed=NAMES,
                      quiet=True, client="local")  # workers=None: one per forced device
    status = json.loads(ds.attrs["campaign_status"])
    assert len(status["workers"]) == 2 and status["batches_done"] == 4
    assert sorted(w["device"] for w in status["workers"].values()) == ["cpu:0", "cpu:1"]
    np.testing.assert_array_equal(ds["device_id"].values, ds["slot"].values % 2)
    sets = worker_cores(2, usable_cores())
    for slot, first, n in zip(ds["slot"].values, ds["first_core"].values, ds["n_cores"].values):
        assert (first, n) == (min(sets[slot]), len(sets[slot]))


# --- the real DEM (cut-down tiny) -----------------------------------------------------------------

def _design_csv(path: Path) -> Path:
    path.write_text("run,friction_pp,rolling_friction_pp\n" + "".join(
        f"{r},{mu:.3f},0.09\n" for r, mu in zip(range(4), [0.36, 0.42, 0.48, 0.40])))
    return path


def _piles(path):
    with xr.open_dataset(path) as ds:
        return {k: ds[k].values.copy() for k in
                ("run", "packing_seed", "repose_angle", "repose_angle_left", "pile_height", "final_sphere_position")}


@pytest.fixture(scope="module")
def one_worker_store(tmp_path_factory, jax_cache):
    """The reference: the design on ONE worker (it fills the compilation cache)."""
    from distributed import Client

    from jaxdem.campaigns.dask import local_cluster
    from jaxdem.campaigns.run import run_repose_campaign

    d = tmp_path_factory.mktemp("one")
    cluster, _ = local_cluster(1, env=jax_cache)
    with cluster, Client(cluster) as client:
        ds = run_repose_campaign(_design_csv(d / "d.csv"), d / "runs.nc", preset="tiny", replicates=1, seed=3,
                                 batch_size=1, quiet=True, measure_image=False, client=client, **TINY)
    return d / "runs.nc", json.loads(ds.attrs["campaign_status"])


def test_dem_store_is_the_same_on_one_and_two_workers(tmp_path, one_worker_store, jax_cache, monkeypatch, capsys):
    """`demcal simulate --workers 2` on the cut-down tiny DEM writes the 1-worker store bit for bit
    (run ids, packing seeds, angles, final piles), batches arriving in any order."""
    from inference.cli import main

    ref_path, ref_status = one_worker_store
    assert ref_status["batches_done"] == 4 and len(ref_status["workers"]) == 1
    for k, v in jax_cache.items():  # inherited by the worker processes
        monkeypatch.setenv(k, v)
    store = tmp_path / "runs.nc"
    rc = main(["simulate", "--workers", "2", "--preset", "tiny", "--design", str(_design_csv(tmp_path / "d.csv")),
               "--out", str(store), "--batch-size", "1", "--seed", "3", "--no-image", "--quiet", "--json", *TINY_CLI])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["run"] == [0, 1, 2, 3] and out["batches_done"] == 4 and out["batches_failed"] == 0
    assert sum(w["batches_done"] for w in out["workers"].values()) == 4
    a, b = _piles(ref_path), _piles(store)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


CLIENT_SCRIPT = """
import sys
sys.path[:0] = [{tests!r}, {root!r}]
from test_repose_distributed import SlowFakeSim, _design, NAMES
from jaxdem.campaigns.run import run_batches

if __name__ == "__main__":
    ds = run_batches(_design(8), SlowFakeSim({marks!r}, 0.4), {store!r}, batch_size=1, allowed=NAMES,
                      client="local", workers=2, quiet=True)
    print(ds.attrs["campaign_status"])
"""


def _children(pid):
    import psutil

    try:
        return [p.pid for p in psutil.Process(pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def test_client_killed_with_sigkill_resumes_with_only_the_missing_batches(tmp_path):
    """A real client process (LocalCluster of 2 workers) killed with SIGKILL mid-campaign; the same
    command again computes only the missing batches; nothing lost or duplicated, the store opens."""
    marks, store = tmp_path / "m", tmp_path / "runs.nc"
    marks.mkdir()
    script = tmp_path / "campaign.py"
    script.write_text(CLIENT_SCRIPT.format(tests=str(Path(__file__).parent), root=str(ROOT), marks=str(marks),
                                           store=str(store)))
    cmd = [sys.executable, str(script)]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    before, kids = None, []
    try:
        t_end = time.time() + 120
        while time.time() < t_end and proc.poll() is None:
            kids = sorted(set(kids) | set(_children(proc.pid)))
            if store.exists():
                with xr.open_dataset(store) as ds:
                    before = {int(r): ds["repose_angle"].sel(run=r).values.copy() for r in ds["run"].values}
                if 2 <= len(before) < 8:
                    break
            time.sleep(0.05)
        kids = sorted(set(kids) | set(_children(proc.pid)))
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        for pid in kids:  # the orphaned worker processes of the killed client
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    assert before and 2 <= len(before) < 8, f"not killed mid-campaign: stored {before}, rc {proc.returncode}"
    with xr.open_dataset(store) as ds:  # the store opens after the kill
        stored = sorted(int(r) for r in ds["run"].values)
    assert len(stored) == len(set(stored)) and set(before) <= set(stored)
    for p in marks.iterdir():
        p.unlink()
    rerun = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    status = json.loads(rerun.stdout.strip().splitlines()[-1])
    assert status["batches_done"] == 8 - len(stored) and status["runs_stored_before"] == len(stored)
    recomputed = sorted(int(p.name.split("-")[0]) for p in marks.iterdir())
    assert recomputed == sorted(set(range(10, 18)) - set(stored))  # only the missing batches ran
    with xr.open_dataset(store) as ds:
        assert ds["run"].values.tolist() == list(range(10, 18))  # every run exactly once
        for r, a in before.items():  # finished runs kept, not recomputed
            np.testing.assert_array_equal(ds["repose_angle"].sel(run=r).values, a)
        np.testing.assert_allclose(ds["repose_angle"].sel(replicate=0), 20 + 20 * np.linspace(0.3, 0.6, 8))
    assert not list(tmp_path.glob(".runs.nc.tmp-*"))


@pytest.mark.parametrize("argv, msg", [
    (["--workers", "0"], "--workers 0 is out of range: allowed >= 1"),
    (["--scheduler", "lokal"], "--scheduler 'lokal' is not a scheduler address"),
    (["--workers", "2", "--scheduler", "tcp://h:1"], "--workers and --scheduler exclude each other"),
])
def test_cli_bad_workers_or_scheduler_exit_2(argv, msg, capsys, tmp_path):
    from inference.cli import main

    assert main(["simulate", "--preset", "tiny", "--quiet", "--out", str(tmp_path / "r.nc"), *argv]) == 2
    err = capsys.readouterr().err
    assert msg in err and len(err.strip().splitlines()) <= 2
    assert not (tmp_path / "r.nc").exists()


def test_local_cluster_has_no_worker_ttl():
    """An embedded cluster never restarts a worker for missed heartbeats (a long batch on a machine that was
    suspended for minutes would start again); dead workers are noticed by their nanny
    (test_worker_killed_mid_task_is_run_again)."""
    from distributed import Client

    from jaxdem.campaigns.dask import local_cluster

    cluster, _ = local_cluster(1)
    with cluster, Client(cluster) as client:
        ttl, callbacks = client.run_on_scheduler(
            lambda dask_scheduler: (dask_scheduler.worker_ttl, list(dask_scheduler.periodic_callbacks)))
    assert ttl is None and "worker-ttl" not in callbacks


# Dask's start_http_server leaves the socket of the busy port to the garbage collector (a ResourceWarning
# raised outside the test, reported by pytest as unraisable): Dask's leak, not ours
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_close_silences_the_workers_first_and_a_busy_port_is_quiet():
    """Closing an embedded cluster first silences Dask's loggers in its worker processes (a heartbeat of a
    busy worker to the closed scheduler logged an error with a traceback, seen at the end of a study), and a
    second embedded cluster, whose dashboard port 8787 the first holds, starts without a warning."""
    import logging
    import warnings

    from distributed import Client

    from jaxdem.campaigns.dask import _silence_workers, local_cluster

    level = lambda: logging.getLogger("distributed").getEffectiveLevel()  # noqa: E731
    first, _ = local_cluster(1, dashboard_address=":8787")
    with first:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            second, _ = local_cluster(1)
        with second, Client(second) as client:
            before = set(client.run(level).values())
            _silence_workers(client)
            after = set(client.run(level).values())
    assert max(before) < logging.CRITICAL and after == {logging.CRITICAL + 1}
