"""Campaigns: batches appended atomically, resume skips finished runs, instability names run and step.

A fake, fast simulator stands in for the DEM, so these tests are independent of it."""
from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from jaxdem.campaigns.design import load_design
from jaxdem.campaigns.run import run_batches
from jaxdem.campaigns.store import CampaignError
from jaxdem.scenarios.base import SimulationUnstable

NAMES = ["friction_pp", "rolling_friction_pp"]


class FakeSim:
    def __init__(self, explode_when=None):
        self.calls = []
        self.explode_when = explode_when

    def __call__(self, batch, progress):
        self.calls.append(batch["run"].values.tolist())
        progress("t = 0.0 s")
        mu = batch["friction_pp"].values
        if self.explode_when is not None and np.any(mu > self.explode_when):
            k = int(np.argmax(mu > self.explode_when))
            raise SimulationUnstable("NaN in positions", run=k, step=1234, time=0.05)
        ang = 20 + 20 * mu[:, None] + np.arange(2)[None, :] * 0.1
        return xr.Dataset(
            {"repose_angle": (("run", "replicate"), ang, {"units": "degree"})},
            coords={"run": batch["run"].values, "replicate": np.arange(2)},
            attrs={"preset": "fake", "config": {"n": 3}},
        )


@pytest.fixture
def design_csv(tmp_path):
    p = tmp_path / "design.csv"
    mu = np.linspace(0.3, 0.6, 7)
    lines = ["friction_pp,rolling_friction_pp"] + [f"{m:.3f},0.1" for m in mu]
    p.write_text("\n".join(lines) + "\n")
    return p


def test_batches_are_stored_and_rerun_skips(tmp_path, design_csv):
    store = tmp_path / "runs.nc"
    sim = FakeSim()
    ds = run_batches(design_csv, sim, store, batch_size=3, allowed=NAMES, quiet=True, config={"preset": "fake"})
    assert sim.calls == [[0, 1, 2], [3, 4, 5], [6]]
    assert ds.sizes == {"run": 7, "replicate": 2}
    np.testing.assert_allclose(ds["repose_angle"].sel(replicate=0), 20 + 20 * np.linspace(0.3, 0.6, 7), rtol=1e-3)
    on_disk = xr.open_dataset(store)
    assert on_disk.sizes["run"] == 7 and on_disk["repose_angle"].attrs["units"] == "degree"
    on_disk.close()
    sim2 = FakeSim()
    ds2 = run_batches(design_csv, sim2, store, batch_size=3, allowed=NAMES, quiet=True, config={"preset": "fake"})
    assert sim2.calls == []
    xr.testing.assert_allclose(ds2["repose_angle"], ds["repose_angle"])
    assert not list(tmp_path.glob(".*tmp*"))


def test_failure_keeps_finished_batches_and_resume_continues(tmp_path, design_csv):
    store = tmp_path / "runs.nc"
    sim = FakeSim(explode_when=0.5)  # mu > 0.5: runs 5 and 6
    with pytest.raises(SimulationUnstable, match=r"run 5.*step 1234") as err:
        run_batches(design_csv, sim, store, batch_size=2, allowed=NAMES, quiet=True)
    assert err.value.run == 5 and err.value.step == 1234
    with xr.open_dataset(store) as kept:
        assert kept["run"].values.tolist() == [0, 1, 2, 3]
    sim_ok = FakeSim()
    ds = run_batches(design_csv, sim_ok, store, batch_size=2, allowed=NAMES, quiet=True)
    assert sim_ok.calls == [[4, 5], [6]]
    assert ds["run"].values.tolist() == list(range(7))


def test_changed_design_or_config_is_refused(tmp_path, design_csv):
    store = tmp_path / "runs.nc"
    run_batches(design_csv, FakeSim(), store, batch_size=4, allowed=NAMES, quiet=True, config={"a": 1})
    with pytest.raises(CampaignError, match="was written with"):
        run_batches(design_csv, FakeSim(), store, allowed=NAMES, quiet=True, config={"a": 2})
    other = load_design(design_csv)
    other["friction_pp"] = other["friction_pp"] + 0.01
    with pytest.raises(CampaignError, match="friction_pp"):
        run_batches(other, FakeSim(), store, allowed=NAMES, quiet=True, config={"a": 1})


def test_load_design_forms_and_errors(tmp_path):
    ds = load_design({"friction_pp": [0.3, 0.4]}, allowed=NAMES, defaults={"rolling_friction_pp": 0.085})
    assert ds["run"].values.tolist() == [0, 1] and float(ds["rolling_friction_pp"][1]) == 0.085
    ds2 = load_design(ds)
    xr.testing.assert_equal(ds, ds2)
    with pytest.raises(CampaignError, match="unknown parameter.*frictio_pp"):
        load_design({"frictio_pp": [0.3]}, allowed=NAMES)
    p = tmp_path / "d.csv"
    p.write_text("run,friction_pp\n10,0.3\n12,abc\n")
    with pytest.raises(CampaignError, match="not numeric"):
        load_design(p)
    p.write_text("run,friction_pp\n10,0.3\n12,0.4\n")
    assert load_design(p)["run"].values.tolist() == [10, 12]
    with pytest.raises(FileNotFoundError):
        load_design(tmp_path / "missing.csv")


def test_config_ignore_allows_resuming_across_measurement_settings(tmp_path, design_csv):
    store = tmp_path / "runs.nc"
    cfg = {"repose_config": {"n_seeds": 250, "n_slices": 12}, "seed": 0}
    run_batches(design_csv, FakeSim(), store, batch_size=3, allowed=NAMES, quiet=True, config=cfg)
    changed = {"repose_config": {"n_seeds": 250, "n_slices": 24}, "seed": 0}
    with pytest.raises(CampaignError, match="was written with"):
        run_batches(design_csv, FakeSim(), store, batch_size=3, allowed=NAMES, quiet=True, config=changed)
    sim = FakeSim()
    run_batches(design_csv, sim, store, batch_size=3, allowed=NAMES, quiet=True, config=changed,
                 config_ignore=["repose_config.n_slices"])
    assert sim.calls == []
    other = {"repose_config": {"n_seeds": 500, "n_slices": 24}, "seed": 0}
    with pytest.raises(CampaignError, match="was written with"):
        run_batches(design_csv, FakeSim(), store, batch_size=3, allowed=NAMES, quiet=True, config=other,
                     config_ignore=["repose_config.n_slices"])
