"""``demcal fit`` from the shell: end to end with the DEM (``tiny``) in the loop, and the bad inputs (one line,
exit 2, nothing written)."""
from __future__ import annotations

import json

import pytest
import xarray as xr

from inference.cli import main

TINY_LAB = """pile,repose_angle,bulk_density,fill_height,at_rest
0,26.7,142.6,0.0278,True
1,37.7,132.5,0.0300,True
2,18.9,137.7,0.0285,True
"""


@pytest.fixture
def lab_csv(tmp_path):
    p = tmp_path / "lab.csv"
    p.write_text(TINY_LAB)
    return p


def _fit(lab, out, *extra):
    return ["fit", "--lab", str(lab), "--preset", "tiny", "--factor", "friction_pp:0.3:0.6", "--out", str(out),
            *extra]


def test_demcal_fit_runs_the_dem_in_the_loop_and_writes_the_contract(lab_csv, tmp_path, capsys):
    out = tmp_path / "fit"
    rc = main(_fit(lab_csv, out, "--budget", "5", "--initial", "3", "--batch", "2", "--response", "bulk_density",
                   "--response", "fill_height", "--sampler", "quick", "--json", "--quiet",
                   "--discrepancy", "fill_height=0.001"))
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    assert s["engine"] == "jaxdem" and s["preset"] == "tiny" and s["piles"] == 5 and s["observables"] == [
        "bulk_density", "fill_height"]
    p = s["parameters"]["friction_pp"]
    assert p["prior_range"] == [0.3, 0.6] and 0.3 <= p["hdi_94"][0] <= p["median"] <= p["hdi_94"][1] <= 0.6
    assert s["cpu_hours"] > 0 and s["discrepancy"] == {"bulk_density": 0.0, "fill_height": 0.001}
    assert s["fixed"]["density"] == 1085.0 and "friction_pp" not in s["fixed"]
    with xr.open_dataset(out / "runs.nc") as ds:
        assert ds.sizes["run"] == 5 and ds.attrs["preset"] == "tiny"
    assert "fill_height N(0, 0.001^2)" in (out / "report.md").read_text()
    # the same command again: nothing simulated, the same answer
    rc = main(_fit(lab_csv, out, "--budget", "5", "--initial", "3", "--batch", "2", "--response", "bulk_density",
                   "--response", "fill_height", "--sampler", "quick", "--json", "--quiet",
                   "--discrepancy", "fill_height=0.001"))
    assert rc == 0 and json.loads(capsys.readouterr().out)["piles"] == 5


def _store(tmp_path, preset="reduced"):
    ds = xr.Dataset({"repose_angle": (("run", "replicate"), [[30.0, 31.0]]),
                     "bulk_density": (("run", "replicate"), [[350.0, 352.0]])},
                    coords={"run": [0], "replicate": [0, 1]},
                    attrs={"source": "jaxdem.scenarios.lifted_cylinder.simulate_repose", "preset": preset})
    ds.to_netcdf(tmp_path / "store.nc")
    return tmp_path / "store.nc"


@pytest.mark.parametrize("case, extra, message", [
    ("unknown observable", ["--response", "angle"], "--response 'angle' is not an observable"),
    ("not in the lab", ["--response", "pile_height"], "--response 'pile_height' is not in the lab"),
    ("factor not in the table", ["--factor", "stiffness:1:2"], "--factor 'stiffness' is not a parameter"),
    ("factor outside its range", ["--factor", "restitution_pp:0.5:1.5"], "outside the parameter's allowed range"),
    ("budget of 0", ["--budget", "0"], "--budget 0 is out of range"),
    ("budget below the start", ["--budget", "2"], "--budget 2 is out of range: allowed >= the initial design"),
    ("prior of no factor", ["--prior", "friction_pw=normal:0.3:0.02"], "--prior 'friction_pw' is not a --factor"),
    ("negative discrepancy", ["--discrepancy", "bulk_density=-1"], "--discrepancy bulk_density=-1 is out of range"),
    ("liggghts with edem", ["--engine", "liggghts"], "rolling"),
    ("unknown kernel", ["--kernel", "quad+spline"], "--kernel 'quad+spline' is not known: allowed quad+matern52"),
])
def test_bad_input_is_one_line_exit_2_and_nothing_written(lab_csv, tmp_path, capsys, case, extra, message):
    out = tmp_path / "never"
    rc = main(_fit(lab_csv, out, *extra))
    err = capsys.readouterr().err
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, (case, err)
    assert not out.exists()


def test_a_lab_of_one_pile_needs_a_stated_sd(tmp_path, capsys):
    lab = tmp_path / "one.csv"
    lab.write_text("repose_angle,bulk_density\n30.0,350.0\n")
    rc = main(_fit(lab, tmp_path / "never"))
    err = capsys.readouterr().err
    assert rc == 2 and "--lab-sd repose_angle=SD" in err and not (tmp_path / "never").exists()


def test_a_lab_store_of_another_preset_is_refused(tmp_path, capsys):
    rc = main(_fit(_store(tmp_path, "reduced"), tmp_path / "never"))
    err = capsys.readouterr().err
    assert rc == 2 and "'reduced' preset, the calibration runs 'tiny'" in err and not (tmp_path / "never").exists()


def test_an_observable_liggghts_cannot_produce_is_refused(tmp_path, capsys):
    lab = tmp_path / "lab.csv"
    lab.write_text("repose_angle,discharge_height_50\n30.0,0.016\n31.0,0.017\n")
    rc = main(_fit(lab, tmp_path / "never", "--engine", "liggghts", "--config", "rolling_model=cdt",
                   "--response", "discharge_height_50"))
    err = capsys.readouterr().err
    assert rc == 2 and "cannot be produced by the liggghts engine" in err and not (tmp_path / "never").exists()


def test_an_out_of_other_settings_is_refused_naming_the_field(lab_csv, tmp_path, capsys):
    out = tmp_path / "fit"
    out.mkdir()
    (out / "settings.json").write_text(json.dumps({"seed": 5}))
    rc = main(_fit(lab_csv, out))
    err = capsys.readouterr().err
    assert rc == 2 and "holds a fit of other settings" in err and sorted(p.name for p in out.iterdir()) == [
        "settings.json"]


def test_the_gp_hyperparameter_and_likelihood_choices_are_the_librarys():
    """The CLI spells its choices out (no sklearn import to build the parser); they must be the library's."""
    from inference.cli import build_parser
    from inference.fit.likelihood import FORMS
    from surrogate.gp import HYPERPARAMETERS

    parser = build_parser()
    fit = next(a for a in parser._subparsers._group_actions[0].choices.values() if a.prog.endswith(" fit"))
    action = next(a for a in fit._actions if a.dest == "length_scales")
    assert tuple(action.choices) == HYPERPARAMETERS
    assert tuple(next(a for a in fit._actions if a.dest == "likelihood").choices) == FORMS
