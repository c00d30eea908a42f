"""demcal reproduce / screen / rsm: JSON keys, paper numbers, bad input -> one line + exit 2."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from inference.cli import main

from paper_factors import BBD_F, PB, PB_F  # noqa: E402
from paper_factors import BBD as _BBD  # noqa: E402

BBD = str(_BBD)


def run_json(capsys, argv):
    rc = main(argv)
    out = capsys.readouterr().out
    assert rc == 0
    return json.loads(out)


def test_rsm_json(capsys):
    d = run_json(capsys, ["rsm", BBD, *BBD_F, "--response", "repose_angle", "--target", "25.34", "--starts", "20",
                          "--json"])
    for key in ["coefficients", "coefficients_natural", "anova", "r2", "adj_r2", "pred_r2", "cv_percent",
                "adeq_precision", "lack_of_fit", "pure_error", "stationary_point", "optimum", "solution_ranges"]:
        assert key in d, key
    assert set(d["coefficients"]) == {"Intercept", "A", "B", "C", "A:B", "A:C", "B:C", "A^2", "B^2", "C^2"}
    assert round(d["coefficients"]["A"], 2) == 1.04 and round(d["coefficients"]["C^2"], 2) == 0.95
    assert round(d["r2"], 4) == 0.9728 and round(d["adj_r2"], 4) == 0.9378 and round(d["cv_percent"], 2) == 1.36
    assert set(d["lack_of_fit"]) == {"ss", "df", "F", "p"} and round(d["lack_of_fit"]["p"], 3) == 0.009
    assert set(d["pure_error"]) == {"ss", "df"} and d["pure_error"]["df"] == 4
    rows = {r["source"]: r for r in d["anova"]}
    assert set(rows["Model"]) == {"source", "ss", "df", "ms", "F", "p"} and round(rows["Model"]["F"], 2) == 27.81
    sp = d["stationary_point"]
    assert sp["kind"] == "saddle" and len(sp["eigenvalues"]) == 3 and set(sp["natural"]) == {
        "friction_pw", "friction_pp", "rolling_friction_pp"}
    assert d["optimum"]["predicted"] == pytest.approx(25.34, abs=1e-6)
    for n, v in {"friction_pw": 0.310, "friction_pp": 0.424, "rolling_friction_pp": 0.085}.items():
        lo, hi = d["solution_ranges"][n]
        assert lo - 1e-3 <= v <= hi + 1e-3


def test_rsm_text(capsys):
    assert main(["rsm", BBD, *BBD_F, "--response", "repose_angle"]) == 0
    assert "Lack of Fit" in capsys.readouterr().out


def test_screen_json(capsys):
    d = run_json(capsys, ["screen", PB, *PB_F, "--response", "repose_angle", "--json"])
    assert set(d) >= {"effects", "anova", "curvature"}
    assert round(d["effects"]["friction_pp"]["F"], 2) == 83.06
    assert round(d["effects"]["youngs_modulus"]["ss"], 2) == 8.57
    assert d["effects"]["friction_pp"]["rank"] == 1
    assert d["curvature"]["p"] > 0.9
    assert d["significant"] == ["friction_pp", "rolling_friction_pp", "friction_pw"]


def _csv(tmp_path, text):
    p = tmp_path / "runs.csv"
    p.write_text(text)
    return str(p)


def _bad(capsys, argv, match):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert match in err, err


def test_bad_input(capsys, tmp_path):
    good = Path(BBD).read_text().splitlines()
    body = [l for l in good if not l.startswith("#")]
    text = "\n".join(body)
    assert "27.70" in text
    missing = _csv(tmp_path, text.replace("27.70", ""))
    _bad(capsys, ["rsm", missing, *BBD_F, "--response", "repose_angle"], "missing or non-numeric")
    (tmp_path / "b.csv").write_text(text.replace("27.70", "abc"))
    _bad(capsys, ["rsm", str(tmp_path / "b.csv"), *BBD_F, "--response", "repose_angle"], "non-numeric")
    _bad(capsys, ["rsm", BBD, *BBD_F, "--factor", "nope:0:1", "--response", "repose_angle"], "not found")
    _bad(capsys, ["rsm", BBD, "--factor", "friction_pw:0.34:0.30", "--factor", "friction_pp:0.36:0.48",
                  "--response", "repose_angle"], "LOW must be < HIGH")
    _bad(capsys, ["rsm", BBD, "--factor", "friction_pw:abc:0.30", "--response", "repose_angle"], "must be numbers")
    few = tmp_path / "few.csv"
    few.write_text("\n".join(body[:8]))
    _bad(capsys, ["rsm", str(few), *BBD_F, "--response", "repose_angle"], "too few runs")
    fac = tmp_path / "fact.csv"
    rows = ["a,b,y"] + [f"{a},{b},{i}" for i, (a, b) in enumerate([(0, 0), (1, 1), (0, 1), (1, 0)] * 3)]
    fac.write_text("\n".join(rows))
    _bad(capsys, ["rsm", str(fac), "--factor", "a:0:1", "--factor", "b:0:1", "--response", "y"], "singular")
    _bad(capsys, ["rsm", str(tmp_path / "none.csv"), *BBD_F, "--response", "y"], "not found")
    _bad(capsys, ["rsm", BBD, *BBD_F, "--response", "repose_angle", "--target", "99"], "desirability limits")
    _bad(capsys, ["screen", PB, "--factor", "friction_pw:0.3:0.4", "--response", "repose_angle"], "run 1")
    _bad(capsys, ["screen", PB, *PB_F[:4], "--factor", "density:885:1285", "--response", "repose_angle"], "twice")
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    _bad(capsys, ["screen", str(empty), *PB_F, "--response", "repose_angle"], "CSV")


def test_reproduce(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out)]) == 0
    assert "compared numbers match" in capsys.readouterr().out
    report = (out / "report.md").read_text()
    for s in ["0.9728", "0.9378", "Lack of fit is significant", "1.26", "S4 (restitution_pp)",
              "## Bayesian calibration", "25.35"]:
        assert s in report, s
    for f in ["pb_pareto.png", "response_surfaces.png", "predicted_vs_actual.png"]:
        assert (out / f).stat().st_size > 1000
    files = report.split("## Files", 1)[1]
    missing = [p.name for p in out.iterdir() if f"`{p.name}`" not in files]
    assert not missing and any(p.name.startswith("bayes_") for p in out.iterdir())
    assert "<!--" not in report and "issue" not in report.lower()
    ds = xr.open_dataset(out / "rsm_fit.nc")
    assert float(ds.coef_coded.sel(term="A")) == pytest.approx(1.04375)
    assert "Tao et al." in ds.attrs["source"] and ds.attrs["seed"] == 0
    ds.close()
    s = json.loads((out / "summary.json").read_text())
    assert s["n_mismatch"] == 5  # Table 4 runs 3-6 (rounded to 1 decimal) and the 0.54 % verification error
    assert np.isclose(s["paper_point_predicted"], 25.351, atol=1e-3)


def test_reproduce_bayesian_hook(tmp_path):
    from inference.paper.reproduce import reproduce

    reproduce(tmp_path, plots=False, n_starts=5, n_iso=100,
              bayesian_section=lambda res, out: f"posterior placeholder, target {res.optimum.target}")
    assert "posterior placeholder, target 25.34" in (tmp_path / "report.md").read_text()


def test_subprocess_smoke():
    r = subprocess.run([sys.executable, "-m", "inference.cli", "rsm", BBD, *BBD_F, "--response", "repose_angle",
                        "--json"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert round(json.loads(r.stdout)["r2"], 4) == 0.9728
    r = subprocess.run([sys.executable, "-m", "inference.cli", "rsm", BBD, "--factor", "x:1:0", "--response", "y"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
