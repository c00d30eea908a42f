"""demcal design: designs as CSVs that simulate takes; the paper's chain on the bundled tables
(screen -> ascent -> Box-Behnken around the best step -> rsm -> calibrate --observations)."""
import json

import numpy as np
import pandas as pd
import pytest

from inference.cli import main

from paper_factors import PB  # noqa: E402
from paper_factors import PB9_F as PB_F  # noqa: E402
F3 = ["--factor", "friction_pw:0.28:0.38", "--factor", "friction_pp:0.30:0.60",
      "--factor", "rolling_friction_pp:0.05:0.17"]


def _json(capsys, argv):
    assert main(argv) == 0, capsys.readouterr().err
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.mark.parametrize("kind, extra, runs", [("pb", ["--center-points", "3"], 7), ("bbd", [], 17),
                                               ("lhs", ["--runs", "9"], 9), ("pb", ["--runs", "8"], 8)])
def test_designs_are_csvs_that_simulate_takes(capsys, tmp_path, kind, extra, runs):
    from jaxdem.campaigns.design import load_design
    from jaxdem.scenarios.lifted_cylinder import PARAMETERS

    out = tmp_path / "d.csv"
    d = _json(capsys, ["design", kind, *F3, *extra, "--seed", "4", "--out", str(out), "--json"])
    assert d["runs"] == runs and d["seed"] == 4 and d["columns"][0] == "run"
    ds = load_design(str(out), allowed=list(PARAMETERS))
    assert ds.sizes["run"] == runs and set(ds.data_vars) == {"friction_pw", "friction_pp", "rolling_friction_pp"}
    lo, hi = float(ds["friction_pp"].min()), float(ds["friction_pp"].max())
    assert 0.30 - 1e-9 <= lo and hi <= 0.60 + 1e-9
    assert out.read_text().startswith("# demcal design")


def test_paper_chain_on_the_bundled_tables(capsys, tmp_path):
    """Screen Table 2, walk the steepest-ascent path (paper rule), bracket the best step of the paper's
    Table 4 angles, fit the BBD and calibrate against the observation Dataset."""
    scr = tmp_path / "screen.json"
    assert main(["screen", PB, *PB_F, "--response", "repose_angle", "--out", str(scr)]) == 0
    capsys.readouterr()
    path = tmp_path / "ascent.csv"
    d = _json(capsys, ["design", "ascent", "--from", str(scr), "--target", "25.34", "--steps", "6",
                       "--out", str(path), "--json"])
    assert set(d["factors"]) == {"friction_pp", "rolling_friction_pp", "friction_pw"}  # the significant ones
    a = pd.read_csv(path, comment="#")
    down = json.loads(scr.read_text())["mean"] > 25.34  # the path heads towards the target
    col = a["friction_pp"]
    assert len(a) == 6 and (col.is_monotonic_decreasing if down else col.is_monotonic_increasing)
    assert a["poisson_ratio"].nunique() == 1  # held at the screening centre
    a["repose_angle"] = [31.6, 27.9, 25.6, 23.2, 21.0, 20.8]  # a path response: step 3 is the best
    runs = tmp_path / "ascent_runs.csv"
    a.to_csv(runs, index=False)
    bbd = tmp_path / "bbd.csv"
    d = _json(capsys, ["design", "bbd", "--from", str(runs), "--response", "repose_angle", "--target", "25.34",
                       "--out", str(bbd), "--json"])
    b = pd.read_csv(bbd, comment="#")
    lo, hi = sorted([a["friction_pp"][1], a["friction_pp"][3]])
    assert len(b) == 17 and b["friction_pp"].min() == pytest.approx(lo) and b["friction_pp"].max() == pytest.approx(hi)
    assert d["held"]["poisson_ratio"] == pytest.approx(0.38)
    rng = np.random.default_rng(0)
    b["repose_angle"] = (25.0 + 20 * (b["friction_pp"] - b["friction_pp"].mean())
                         + 50 * (b["rolling_friction_pp"] - b["rolling_friction_pp"].mean())
                         + rng.normal(0, 0.1, len(b)))
    b.to_csv(tmp_path / "bbd_runs.csv", index=False)
    names = ["--factor", "friction_pw", "--factor", "friction_pp", "--factor", "rolling_friction_pp"]
    r = _json(capsys, ["rsm", str(tmp_path / "bbd_runs.csv"), *names, "--response", "repose_angle",
                       "--target", "25.34", "--json"])
    assert r["optimum"]["predicted"] == pytest.approx(25.34, abs=1e-3)
    assert main(["observe", "--paper", "--repose-angle-sd", "1.0", "--out", str(tmp_path / "obs.nc")]) == 0
    capsys.readouterr()
    c = _json(capsys, ["calibrate", str(tmp_path / "bbd_runs.csv"), *names, "--response", "repose_angle",
                       "--observations", str(tmp_path / "obs.nc"), "--surrogate", "rsm", "--no-surrogate-variance",
                       "--sim-sd", "0.1", "--walkers", "16", "--ensembles", "2", "--max-steps", "400", "--json"])
    assert c["observation"] == {"mean": 25.34, "sd": 1.0, "n": 10, "source": str(tmp_path / "obs.nc")}
    assert set(c["posterior"]) == {"friction_pw", "friction_pp", "rolling_friction_pp"}


def test_gradient_rule_and_top(capsys, tmp_path):
    scr = tmp_path / "screen.json"
    assert main(["screen", PB, *PB_F, "--response", "repose_angle", "--out", str(scr)]) == 0
    capsys.readouterr()
    d = _json(capsys, ["design", "ascent", "--from", PB, *PB_F, "--response", "repose_angle", "--rule", "gradient",
                       "--top", "2", "--step", "0.4", "--steps", "4", "--out", str(tmp_path / "g.csv"), "--json"])
    assert d["runs"] == 4 and len(d["factors"]) == 2 and d["design"].startswith("steepest_ascent")


@pytest.mark.parametrize("argv, msg", [
    (["pb", "--factor", "a:1:0"], "LOW must be < HIGH"),
    (["pb", "--factor", "a:0:1", "--factor", "b:0:1", "--runs", "6"], "multiple of 4"),
    (["bbd", "--factor", "a:0:1", "--factor", "b:0:1"], "at least 3 factors"),
    (["lhs", "--factor", "a:0:1"], "--runs"),
    (["pb", "--factor", "a:0:1", "--factor", "b:0:1", "--center-points", "-1"], "--center-points"),
    (["ascent", "--factor", "a:0:1"], "--from"),
    (["ascent", "--from", "/nonexistent/screen.json"], "not found"),
    (["ascent", "--from", PB, "--top", "2"], "--response"),
    (["ascent", "--from", PB, *PB_F, "--response", "repose_angle", "--path-factor", "density_x"], "was not screened"),
    (["bbd", "--from", PB, "--response", "repose_angle"], "--target"),
    (["lhs", "--factor", "a:0:1", "--runs", "4", "--from", PB], "--from is for ascent and bbd"),
])
def test_design_bad_input(capsys, tmp_path, argv, msg):
    out = tmp_path / "d.csv"
    assert main(["design", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and msg in err[0], err
    assert not out.exists()


def test_design_out_unwritable(capsys, tmp_path):
    (tmp_path / "f").write_text("")
    assert main(["design", "pb", *F3, "--out", str(tmp_path / "f" / "d.csv")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
