"""Errors a new user meets (issue #17): an output that cannot be written, Ctrl-C in a campaign, a store
written with other settings, a damaged netCDF file.  Each is one line on stderr, exit 2 (130 for
Ctrl-C), nothing half written, and every finished batch kept."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from inference.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _one_line_error(capsys, argv, *msgs, rc=2):
    assert main(argv) == rc
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and all(m in err[0] for m in msgs), err
    return err[0]


def _unwritable(tmp_path, kind, name):
    """An output path that cannot be written even by root: inside a file, or in /proc."""
    if kind == "in_a_file":
        (tmp_path / "somefile.txt").write_text("keep me\n")
        return str(tmp_path / "somefile.txt" / name), "somefile.txt is a file, not a folder"
    return f"/proc/demcal-test-{os.getpid()}/{name}", "cannot create a file in /proc"


def _nothing_written(tmp_path):
    assert (not (tmp_path / "somefile.txt").exists()
            or (tmp_path / "somefile.txt").read_text() == "keep me\n")
    assert sorted(p.name for p in tmp_path.iterdir()) in ([], ["somefile.txt"])


# 1. reproduce / observe with an output that cannot be written --------------------------------------

@pytest.mark.parametrize("kind", ["in_a_file", "proc"])
def test_reproduce_out_unwritable_is_one_line(capsys, tmp_path, kind):
    out, msg = _unwritable(tmp_path, kind, "sub")
    _one_line_error(capsys, ["reproduce", "--out", out, "--no-plots", "--no-bayes"], "--out", msg)
    _nothing_written(tmp_path)


@pytest.mark.parametrize("kind", ["in_a_file", "proc"])
def test_observe_out_unwritable_is_one_line(capsys, tmp_path, kind):
    out, msg = _unwritable(tmp_path, kind, "obs.nc")
    _one_line_error(capsys, ["observe", "--paper", "--out", out], "--out", msg)
    _nothing_written(tmp_path)


def test_observe_out_written_atomically(capsys, tmp_path):
    out = tmp_path / "obs.nc"
    assert main(["observe", "--paper", "--out", str(out), "--json"]) == 0
    capsys.readouterr()
    with xr.open_dataset(out) as ds:
        assert "repose_angle_mean" in ds
    assert [p.name for p in tmp_path.iterdir()] == ["obs.nc"]  # no temporary file left


# 2. the output check really writes (root passes every permission check) -----------------------------

@pytest.mark.parametrize("kind", ["in_a_file", "proc"])
def test_simulate_out_unwritable_refused_before_simulating(capsys, tmp_path, monkeypatch, kind):
    import jaxdem.campaigns.run

    def never(*a, **k):
        raise AssertionError("simulated although --out cannot be written")

    monkeypatch.setattr(jaxdem.campaigns.run, "run_campaign", never)
    monkeypatch.setattr(jaxdem.campaigns.run, "simulate", never)
    out, msg = _unwritable(tmp_path, kind, "x.nc")
    _one_line_error(capsys, ["simulate", "--preset", "tiny", "--quiet", "--out", out], "--out", msg)
    _nothing_written(tmp_path)


def test_output_check_creates_a_file_for_real(tmp_path, monkeypatch):
    """A folder whose permission bits allow writing but where no file can be made (a read-only mount,
    a full disk, /proc as root) is refused; the probe leaves nothing behind."""
    import tempfile

    from inference.cli import CLIError
    from inference.cli._common import check_writable_dir, check_writable_file

    check_writable_file(tmp_path / "new" / "a.nc")
    check_writable_dir(tmp_path / "out")
    assert list(tmp_path.iterdir()) == []

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(tempfile, "mkstemp", full)
    with pytest.raises(CLIError, match=f"--out {tmp_path}/a.nc: cannot create a file in {tmp_path}: No space left"):
        check_writable_file(tmp_path / "a.nc")
    with pytest.raises(CLIError, match="cannot create a file in"):
        check_writable_dir(tmp_path / "out" / "deeper")


# Ctrl-C as a shell delivers it: Python's own SIGINT handler, whatever the test process inherited (a test run
# elsewhere in the same pytest worker process was seen to leave SIGINT ignored; children inherit SIG_IGN)


def _default_sigint():
    """In the child before exec: SIGINT back to its default, so Python installs KeyboardInterrupt."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture(autouse=True)
def _python_sigint_handler():
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


# 3. Ctrl-C in a campaign: one line, exit 130, finished batches kept, the same command resumes -------

DESIGN = "friction_pp\n0.40\n0.42\n0.44\n0.46\n0.48\n"  # 5 short batches: time to interrupt


#: tiny cut down further (machinery, not physics; as tests/cli/test_cli_options.py's TINY): short batches
CUT_DOWN = [f"--config={k}={v}" for k, v in dict(n_seeds=6, settle_time=0.004, rest_time=0.004, lift_speed=2.0,
                                                  chunk_steps=100).items()]


def _simulate_cmd(design, store, *extra):
    return [sys.executable, "-m", "inference.cli", "simulate", "--preset", "tiny", *CUT_DOWN, "--design", str(design),
            "--batch-size", "1", "--no-image", "--quiet", "--out", str(store), *extra]


def _stored_runs(store):
    try:
        with xr.open_dataset(store) as ds:
            return ds["run"].values.tolist()
    except Exception:  # not there yet
        return []


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
    """``demcal simulate`` (4 runs, batches of 1) sent SIGINT, as by Ctrl-C to its process group, once
    the first batch is in the store; then the same command again.  Returns what both did."""
    d = tmp_path_factory.mktemp("ctrl_c")
    design, store = d / "design.csv", d / "runs.nc"
    design.write_text(DESIGN)
    cmd = _simulate_cmd(design, store)
    t0 = time.time()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_default_sigint)
    try:
        while proc.poll() is None and not _stored_runs(store) and time.time() - t0 < 120:
            time.sleep(0.05)
        kept_at_signal = _stored_runs(store)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    kept = _stored_runs(store)
    first = {"rc": proc.returncode, "stdout": out, "stderr": err, "kept_at_signal": kept_at_signal, "kept": kept}
    with xr.open_dataset(store) as ds:
        before = ds["repose_angle"].sel(run=kept).values.copy()
    rerun = subprocess.run([*cmd, "--json"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    return {"first": first, "before": before, "rerun": rerun, "design": design, "store": store, "d": d,
            "seconds": time.time() - t0}


def test_ctrl_c_is_one_line_exit_130_and_the_same_command_resumes(interrupted):
    first, rerun = interrupted["first"], interrupted["rerun"]
    assert first["kept_at_signal"], f"the first batch was never stored: {first['stderr'][-2000:]}"
    assert first["rc"] == 130, first["stderr"][-2000:]
    err = first["stderr"].strip().splitlines()
    assert "Traceback" not in first["stderr"] and len(err) == 1, first["stderr"]
    n = len(first["kept"])
    assert 1 <= n < 5, f"interrupted too late: {first['kept']}"
    assert err[0] == (f"demcal simulate: interrupted: {n} of 5 batches kept in runs.nc ({n} of 5 runs); "
                      "rerun the same command to resume")
    assert not list(interrupted["d"].glob(".runs.nc.tmp-*"))
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    out = json.loads(rerun.stdout.strip().splitlines()[-1])
    assert out["run"] == [0, 1, 2, 3, 4] and out["batches_done"] == 5 - n  # only the missing batches ran
    with xr.open_dataset(interrupted["store"]) as ds:
        assert ds["run"].values.tolist() == [0, 1, 2, 3, 4]
        np.testing.assert_array_equal(ds["repose_angle"].sel(run=first["kept"]).values, interrupted["before"])
    assert interrupted["seconds"] < 150  # the fixture's wall time: < 60 s on an idle 2-core machine


DASK_CLIENT = """
import sys
sys.path[:0] = [{tests!r}, {root!r}]
from test_repose_distributed import SlowFakeSim, _design, NAMES
from jaxdem.campaigns.run import CampaignInterrupted, run_batches

if __name__ == "__main__":
    try:
        run_batches(_design(8), SlowFakeSim({marks!r}, 0.5), {store!r}, batch_size=1, allowed=NAMES,
                     client="local", workers=2, quiet=True)
    except CampaignInterrupted as exc:
        print(exc, file=sys.stderr)
        sys.exit(130)
"""


def test_ctrl_c_with_dask_workers_closes_the_cluster_quietly(tmp_path):
    """Ctrl-C (SIGINT to the process group: client and worker processes) during a campaign on an embedded
    LocalCluster of 2 workers: no traceback of any worker, no Dask warning, the cluster is closed, the
    finished batches are kept."""
    marks, store = tmp_path / "m", tmp_path / "runs.nc"
    marks.mkdir()
    script = tmp_path / "campaign.py"
    script.write_text(DASK_CLIENT.format(tests=str(ROOT / "tests" / "repose"), root=str(ROOT), marks=str(marks),
                                         store=str(store)))
    proc = subprocess.Popen([sys.executable, str(script)], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=_default_sigint)
    import psutil

    kids = set()
    try:
        t_end = time.time() + 60
        while proc.poll() is None and len(_stored_runs(store)) < 2 and time.time() < t_end:
            kids |= {c.pid for c in psutil.Process(proc.pid).children(recursive=True)}
            time.sleep(0.05)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err[-3000:]
    assert err.strip().splitlines() == [err.strip()] and "Traceback" not in err and "WARNING" not in err, err
    assert err.startswith("interrupted: ") and "batches kept in runs.nc" in err, err
    kept = _stored_runs(store)
    assert 2 <= len(kept) < 8 and len(kept) == len(set(kept))
    assert len(kids) >= 2  # the two worker processes were seen
    time.sleep(0.5)
    left = [pid for pid in kids if psutil.pid_exists(pid) and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE]
    assert not left  # the cluster's worker processes are gone


def test_interrupt_defers_to_after_the_store_write(tmp_path):
    """A KeyboardInterrupt inside a batch: the campaign raises CampaignInterrupted counting what is
    stored; a SIGINT during the store's write waits until the write is done."""
    from jaxdem.campaigns.run import CampaignInterrupted, run_batches
    from jaxdem.campaigns.store import deferred_sigint

    calls = []

    def sim(batch, progress):
        calls.append(batch["run"].values.tolist())
        if len(calls) == 3:
            raise KeyboardInterrupt
        ids = batch["run"].values
        return xr.Dataset({"repose_angle": (("run",), 20 + batch["friction_pp"].values)}, coords={"run": ids})

    design = {"friction_pp": [0.3, 0.4, 0.5, 0.6, 0.7]}
    with pytest.raises(CampaignInterrupted) as exc:
        run_batches(design, sim, tmp_path / "s.nc", batch_size=2, quiet=True)
    e = exc.value
    assert (e.runs_kept, e.runs_in_design, e.batches_done, e.batches_to_run) == (4, 5, 2, 3)
    assert str(e) == "interrupted: 2 of 3 batches kept in s.nc (4 of 5 runs); rerun the same call to resume"
    assert _stored_runs(tmp_path / "s.nc") == [0, 1, 2, 3]
    calls.clear()
    calls.extend([None, None])  # the next batch is the interrupted third call
    with pytest.raises(CampaignInterrupted, match="no batch finished; s.nc still holds 4 of 5 runs"):
        run_batches(design, sim, tmp_path / "s.nc", batch_size=2, quiet=True)
    with pytest.raises(CampaignInterrupted, match="^interrupted: nothing was finished, nothing written$"):
        calls[:] = [None, None]
        run_batches(design, sim, tmp_path / "new.nc", batch_size=2, quiet=True)
    assert not (tmp_path / "new.nc").exists()
    done = []
    with pytest.raises(KeyboardInterrupt):
        with deferred_sigint():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
            done.append("written")
    assert done == ["written"]


# 4. a store written with other settings: the differing fields by name, both values -------------------

def _copy_store(interrupted, tmp_path):
    store = tmp_path / "runs.nc"
    store.write_bytes(interrupted["store"].read_bytes())
    return store


def _argv(interrupted, store, *extra):
    return ["simulate", "--preset", "tiny", *CUT_DOWN, "--design", str(interrupted["design"]), "--batch-size", "1",
            "--no-image", "--quiet", "--out", str(store), *extra]


@pytest.mark.parametrize("extra, msgs", [
    (["--config", "rolling_model=cdt"],
     ["runs.nc was written with rolling_model=edem, this command asks for rolling_model=cdt; "
      "use another --out or the same settings"]),
    (["--replicates", "2"], ["runs.nc was written with replicates=1, this command asks for replicates=2"]),
    (["--config", "rolling_model=cdt", "--seed", "4"],
     ["was written with rolling_model=edem, seed=0, this command asks for rolling_model=cdt, seed=4"]),
])
def test_resume_with_other_settings_names_the_fields(capsys, tmp_path, interrupted, extra, msgs):
    store = _copy_store(interrupted, tmp_path)
    before = store.read_bytes()
    _one_line_error(capsys, _argv(interrupted, store, *extra), *msgs)
    assert store.read_bytes() == before


def test_resume_with_another_design_names_the_parameter_and_run(capsys, tmp_path, interrupted):
    store = _copy_store(interrupted, tmp_path)
    design = tmp_path / "design.csv"
    design.write_text(DESIGN.replace("0.42", "0.43"))
    argv = _argv(interrupted, store)
    argv[argv.index("--design") + 1] = str(design)
    _one_line_error(capsys, argv, "runs.nc was written with friction_pp=0.42 (run 1), this command asks for "
                                  "friction_pp=0.43 (run 1); use another --out or the same settings")


def _drop_config_field(store, field):
    with xr.open_dataset(store) as ds:
        ds = ds.load()
    cfg = json.loads(ds.attrs["campaign_config"])
    del cfg["repose_config"][field]
    ds.attrs["campaign_config"] = json.dumps(cfg, sort_keys=True)
    os.remove(store)
    ds.to_netcdf(store)


def test_a_field_the_store_lacks_counts_as_its_default(capsys, tmp_path, interrupted):
    """A store written before ``limit_normal_force`` existed resumes when the command asks for its
    default; asking for another value is refused naming the field."""
    store = _copy_store(interrupted, tmp_path)
    _drop_config_field(store, "limit_normal_force")
    assert main([*_argv(interrupted, store), "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["run"] == [0, 1, 2, 3, 4] and out["batches_done"] == 0  # resumed, nothing to run
    _one_line_error(capsys, _argv(interrupted, store, "--config", "limit_normal_force=true"),
                    "runs.nc was written with limit_normal_force unset (the default, false), this command asks "
                    "for limit_normal_force=true")


def test_config_differences_field_by_field():
    from jaxdem.campaigns.store import UNSET, config_differences

    a = json.dumps({"repose_config": {"n": 3, "m": "edem"}, "seed": 0})
    assert config_differences(a, a) == []
    b = json.dumps({"repose_config": {"n": 4, "m": "edem", "new": True}, "seed": 0})
    assert config_differences(a, b) == [("repose_config.n", 3, 4), ("repose_config.new", UNSET, True)]
    assert config_differences(a, b, defaults={"repose_config.new": True}) == [("repose_config.n", 3, 4)]
    assert config_differences(a, b, ignore=["repose_config.n"], defaults={"repose_config.new": True}) == []
    c = json.dumps({"repose_config": {"n": 3}, "seed": 0})  # a field this call no longer has
    assert config_differences(a, c) == [("repose_config.m", "edem", UNSET)]


# 5. a damaged netCDF file: named, one line, exit 2, never overwritten --------------------------------

def _damage(path, how):
    if how == "random":
        path.write_bytes(np.random.default_rng(0).bytes(4000))
    elif how == "empty":
        path.write_bytes(b"")
    else:  # a real netCDF file cut in half
        xr.Dataset({"a": ("x", np.arange(2000.0))}).to_netcdf(path)
        data = path.read_bytes()
        path.write_bytes(data[:len(data) // 2])
    return path.read_bytes()


@pytest.mark.parametrize("how", ["random", "empty", "truncated"])
def test_open_netcdf_names_a_damaged_file(tmp_path, how):
    from inference.cli import CLIError
    from inference.cli._common import open_netcdf

    path = tmp_path / "bad.nc"
    _damage(path, how)
    with pytest.raises(CLIError) as exc:
        open_netcdf(path, "runs store")
    msg = str(exc.value)
    assert msg.startswith(f"{path} is damaged or not a netCDF file (") and "\n" not in msg, msg


def test_calibrate_observations_damaged_is_one_line(capsys, tmp_path):
    obs = tmp_path / "obs.nc"
    _damage(obs, "random")
    runs = tmp_path / "runs.csv"
    runs.write_text("friction_pp,repose_angle\n0.3,20\n0.4,22\n0.5,24\n0.6,26\n")
    _one_line_error(capsys, ["calibrate", str(runs), "--factor", "friction_pp:0.3:0.6", "--response",
                             "repose_angle", "--observations", str(obs)],
                    f"{obs} is damaged or not a netCDF file (")


@pytest.mark.parametrize("how", ["random", "truncated"])
def test_simulate_refuses_a_damaged_store_and_leaves_it(capsys, tmp_path, monkeypatch, how):
    from jaxdem.campaigns import engines

    def never(*a, **k):
        raise AssertionError("simulated into a damaged store")

    monkeypatch.setitem(engines.ENGINES, "jaxdem", engines.Engine("jaxdem", never))
    store = tmp_path / "runs.nc"
    before = _damage(store, how)
    _one_line_error(capsys, ["simulate", "--preset", "tiny", "--quiet", "--out", str(store)],
                    f"{store} is damaged or not a netCDF file (", "it is left as it is")
    assert store.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs.nc"]


def test_ctrl_c_in_any_command_is_one_line_and_exit_130(monkeypatch, capsys, tmp_path):
    """Ctrl-C in a command other than simulate (calibrate, reproduce, ...): one line, exit 130."""
    import inference.cli.reproduce as rep
    from inference.cli import main

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(rep, "run", interrupted)
    rc = main(["reproduce", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 130 and err == ["demcal reproduce: interrupted (files this command was writing may be incomplete)"]
