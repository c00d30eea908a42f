"""studies/rolling_cross_check.py: its statistics from synthetic stores (no DEM) and its refusals."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from studies._common import load_study

ROOT = Path(__file__).resolve().parents[2]


def _study():
    return load_study("rolling_cross_check")


def _store(path, angles_low, angles_high, density):
    lo, hi = np.asarray(angles_low, float), np.asarray(angles_high, float)
    ds = xr.Dataset({"rolling_friction_pp": ("run", [0.05, 0.17]),
                     "repose_angle": (("run", "replicate"), np.stack([lo, hi])),
                     "bulk_density": (("run", "replicate"), np.full((2, len(lo)), density)),
                     "cpu_seconds": (("run", "replicate"), np.full((2, len(lo)), 10.0))})
    ds.to_netcdf(path)


def test_summary_differences_and_effects(tmp_path):
    S = _study()
    a = S.parse(["--out", str(tmp_path), "--models", "epsd", "--packings", "3", "--report-only"])
    _store(S.store(a, "jaxdem", "epsd"), [20, 21, 22], [24, 25, 26], 400.0)
    _store(S.store(a, "liggghts", "epsd"), [19, 20, 21], [21, 22, 23], 330.0)
    s = S.summarise(a)["epsd"]
    assert s["jaxdem"]["repose_angle"]["low"]["mean"] == pytest.approx(21.0)
    assert s["jaxdem"]["repose_angle"]["low"]["se"] == pytest.approx(1 / np.sqrt(3))
    assert s["jaxdem"]["repose_angle"]["effect"]["value"] == pytest.approx(4.0)
    assert s["liggghts"]["repose_angle"]["effect"]["value"] == pytest.approx(2.0)
    assert s["difference"]["repose_angle"]["high"]["value"] == pytest.approx(3.0)
    assert s["difference"]["repose_angle"]["high"]["se"] == pytest.approx(np.sqrt(2 / 3))
    assert s["difference"]["bulk_density"]["low"]["value"] == pytest.approx(70.0)
    assert s["jaxdem"]["cpu_seconds_per_pile"] == pytest.approx(10.0)  # stored per run and replicate here
    assert "repose_angle_silhouette" not in s["difference"]  # absent from the stores: left out, not invented
    text = S.report(a, S.summarise(a))
    assert "jaxdem `epsd` vs LIGGGHTS `epsd2`" in text and "+3.00" in text


@pytest.mark.parametrize("argv", [["--packings", "1"], ["--workers", "0"], ["--models", "edem"]])
def test_bad_arguments_exit_2(argv):
    with pytest.raises(SystemExit) as exc:
        _study().parse(argv)
    assert exc.value.code == 2
