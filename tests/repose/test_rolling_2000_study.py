"""studies/rolling_2000.py (issue #35 at 2000 seeds, not run yet): its plan, and its statistics from synthetic
stores (no DEM)."""
from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from studies._common import load_study


def _study():
    return load_study("rolling_2000")


def _store(path, angles):
    path.parent.mkdir(parents=True, exist_ok=True)
    a = np.atleast_2d(np.asarray(angles, float))
    xr.Dataset({"repose_angle": (("run", "replicate"), a)}).to_netcdf(path)


def test_plan_and_choices_report(tmp_path, capsys):
    S = _study()
    assert S.main(["--part", "choices", "--out", str(tmp_path)]) == 0
    assert "edem_sphere" in capsys.readouterr().out
    js = S.jobs("choices", tmp_path)
    _store(js[0].store, [30.0, 31.0, 29.0])
    _store(next(j for j in js if j.name == "edem_sphere").store, [28.0, 29.5, 26.5])  # -2, -1.5, -2.5
    s = S.summarise_choices(js)
    assert set(s) == {"base", "edem_sphere"}
    assert s["edem_sphere"]["minus_base"]["value"] == pytest.approx(-2.0)
    assert s["edem_sphere"]["minus_base"]["se"] == pytest.approx(np.std([-2, -1.5, -2.5], ddof=1) / np.sqrt(3))
    assert "-2.00 +- 0.29 (n 3)" in S.report("choices", s)


def test_effects_compare_the_codes(tmp_path):
    S = _study()
    js = S.jobs("effects", tmp_path)
    assert [j.changes["rolling_model"] for j in js] == ["cdt_notorsion", "cdt_notorsion", "epsd2", "epsd2"]
    d = S.effect_design()
    assert len(d) == 6 and list(d["level"]) == ["low", "high"] * 3
    rng = np.random.default_rng(0)
    base = rng.normal(25, 1, 4)
    jd = np.stack([base + (1.0 if lv == "high" else 0.0) for lv in d["level"]])  # every effect +1 deg
    # LIGGGHTS: every effect +3 deg, its level 1.5 deg above jaxdem's
    lg = np.stack([base + 0.5 + (3.0 if lv == "high" else 0.0) for lv in d["level"]])
    _store(js[0].store, jd)
    _store(js[1].store, lg)
    s = S.summarise_effects(js)
    diff = s["cdt_difference"]
    for f in S.FACTORS:
        assert s["cdt_jaxdem"]["effects"][f]["value"] == pytest.approx(1.0)
        assert diff["effects"][f]["value"] == pytest.approx(-2.0)
    assert diff["level"]["value"] == pytest.approx(-0.5 - 1.0)
    assert "epsd2_difference" not in s  # its stores are missing: left out, not invented
    assert "cdt_difference" in S.report("effects", s)


@pytest.mark.parametrize("argv", [["--part", "choices", "--packings", "1"], ["--stage", "plan"]])
def test_bad_arguments_exit_2(argv):
    with pytest.raises(SystemExit) as exc:
        _study().parse(argv)
    assert exc.value.code == 2
