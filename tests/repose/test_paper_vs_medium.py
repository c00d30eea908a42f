"""studies/paper_vs_medium.py: paired differences from synthetic stores (no DEM), the pairing check, refusals."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from studies._common import load_study

ROOT = Path(__file__).resolve().parents[2]


def _study():
    return load_study("paper_vs_medium")


def _store(path, angles, seeds=(0, 1000), dt=1e-5):
    n = len(angles)
    ds = xr.Dataset({"repose_angle": (("run", "replicate"), np.asarray(angles, float)[:, None]),
                     "packing_seed": (("run", "replicate"), np.asarray(seeds)[:, None]),
                     "at_rest": (("run", "replicate"), np.ones((n, 1), bool)),
                     "cpu_seconds": ("run", np.full(n, 100.0 / dt * 1e-5))}, attrs={"dt": dt})
    ds.to_netcdf(path)


def test_paired_differences(tmp_path):
    S = _study()
    a = S.parse(["--out", str(tmp_path), "--report-only"])
    _store(tmp_path / "paper.nc", [30.0, 33.0], dt=2e-6)
    _store(tmp_path / "medium.nc", [29.0, 31.0])
    s = S.summarise(a)
    d = s["repose_angle"]["difference"]
    assert d["mean"] == pytest.approx(1.5) and d["sd"] == pytest.approx(np.std([1.0, 2.0], ddof=1))
    assert s["repose_angle"]["medium"]["sd"] == pytest.approx(np.std([29.0, 31.0], ddof=1))
    assert s["dt"] == {"paper": 2e-6, "medium": 1e-5} and "bulk_density" not in s
    assert "+1.5 +- 0.5" in S.report(a, s)
    assert s["cpu_seconds"]["difference"]["mean"] == pytest.approx(400.0)  # a per-run variable: one per pile


def test_unpaired_stores_are_refused(tmp_path):
    S = _study()
    a = S.parse(["--out", str(tmp_path), "--report-only"])
    _store(tmp_path / "paper.nc", [30.0, 33.0], seeds=(0, 1))
    _store(tmp_path / "medium.nc", [29.0, 31.0])
    with pytest.raises(ValueError, match="not paired"):
        S.summarise(a)


@pytest.mark.parametrize("argv", [["--packings", "1"], ["--workers", "0"]])
def test_bad_arguments_exit_2(argv):
    with pytest.raises(SystemExit) as exc:
        _study().parse(argv)
    assert exc.value.code == 2
