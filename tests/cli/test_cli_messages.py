"""Issue #17 (a new user's report): what the analysis commands say about the runs they read.

Piles that never came to rest (``at_rest``) are named, with their share, and kept or left out on request;
``--replicates mean`` over one valid replicate says so; messages name the real factor, value and run ids;
printed tables leave out all-NaN columns; design headers do not print a fake seed; units are the store's;
``calibrate --json`` lists every file; the README's analysis examples run as written.  Every runs store is
built here in the layout of ``demcal simulate --out`` (no DEM is run).
"""
from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr


from paper_factors import ASCENT, BBD, BBD_F, PB, PB_F, run_main  # noqa: E402

README = Path(__file__).resolve().parents[2] / "README.md"
MCMC = ["--walkers", "16", "--ensembles", "2", "--max-steps", "200"]


_run = run_main


def _ok(argv) -> tuple[dict | str, list]:
    """(the JSON object, or the text, on stdout; the stderr lines) of a run that must succeed."""
    rc, out, err = _run(argv)
    assert rc == 0, err
    return (json.loads(out) if "--json" in map(str, argv) else out), err.strip().splitlines()


def _bad(argv, *msgs) -> str:
    rc, _, err = _run(argv)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, (rc, lines)
    for m in msgs:
        assert m in lines[0], (m, lines[0])
    return lines[0]


def _store(csv, path: Path, spread=0.2, *, unrested=(), replace=(), nan=(), runs=None, at_rest=True) -> Path:
    """A runs store as demcal simulate writes it: the table's angle -/+ ``spread`` in replicates 0/1
    (``units`` degree), the parameters per run (``paper_symbol``, ``units``), ``at_rest`` per run and
    replicate, False at the (run, replicate) of ``unrested``; ``replace`` {(run, rep): angle}; ``nan`` the
    (run, rep) without an angle; ``runs``: only the first ``runs`` rows of the table."""
    df = pd.read_csv(csv, comment="#")
    if runs is not None:
        df = df.iloc[:runs]
    ids = df["run"].to_numpy()
    ang = df["repose_angle"].to_numpy()[:, None] + np.array([-spread, spread])
    rest = np.ones(ang.shape, bool)
    row = {r: i for i, r in enumerate(ids)}
    for r, q in unrested:
        rest[row[r], q] = False
    for (r, q), v in dict(replace).items():
        ang[row[r], q] = v
    for r, q in nan:
        ang[row[r], q] = np.nan
    ds = xr.Dataset({"repose_angle": (("run", "replicate"), ang, {"units": "degree"}),
                     "repose_angle_image": (("run", "replicate"), np.full(ang.shape, np.nan), {"units": "degree"})},
                    coords={"run": ids, "replicate": [0, 1]})
    if at_rest:
        ds["at_rest"] = (("run", "replicate"), rest)
    for name in [c for c in df.columns if c not in ("run", "repose_angle")]:
        ds[name] = ("run", df[name].to_numpy(float), {"paper_symbol": name, "units": "1"})
    ds.attrs.update(source="jaxdem.repose.simulate_repose", preset="tiny")
    ds.to_netcdf(path)
    return path


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    d = tmp_path_factory.mktemp("stores")
    # run 4: one replicate at 78 deg that never came to rest; run 7: neither pile at rest; run 9: one NaN replicate
    bbd = _store(BBD, d / "bbd.nc", unrested=[(4, 1), (7, 0), (7, 1)], replace={(4, 1): 78.0}, nan=[(9, 0)])
    return {"bbd": bbd, "plain": _store(BBD, d / "plain.nc", at_rest=False), "dir": d}


# ----------------------------------------------------------------------------- 2. piles that never came to rest


def test_unrested_piles_are_named_with_their_share_and_kept_by_default(stores):
    base = ["rsm", stores["bbd"], "--response", "repose_angle", "--missing", "drop", "--json"]
    kept, err = _ok(base)
    rest = [ln for ln in err if "never came to rest" in ln]
    assert len(rest) == 1, err
    assert "3 of 34 piles" in rest[0] and "run 4 replicate 1 (1 of 2 piles)" in rest[0]
    assert "run 7 replicates 0, 1 (2 of 2 piles)" in rest[0]
    assert any("kept" in ln and "--at-rest all" in ln for ln in err), err
    a = kept["at_rest"]
    assert a["mode"] == "all" and a["piles"] == 34 and a["not_at_rest"] == 3 and a["left_out"] == 0
    assert a["share"] == pytest.approx(3 / 34) and a["share_by_run"] == {"4": 0.5, "7": 1.0}
    assert {"run": 4, "replicate": 1} in a["unrested"]
    assert kept["n_runs"] == 33  # 34 piles, run 9 replicate 0 has no angle: only that one left out

    only, err = _ok([*base, "--at-rest", "only"])
    assert only["n_runs"] == 30 and only["at_rest"]["mode"] == "only" and only["at_rest"]["left_out"] == 3
    assert only["at_rest"]["runs_left_out"] == [7]
    assert any("left out those 3 pile(s) (--at-rest only)" in ln and "7" in ln for ln in err), err
    assert only["r2"] > kept["r2"]  # the 78 deg pile was in the fit by default, and said so

    # a CSV and a store without at_rest: nothing to say
    plain, err = _ok(["rsm", stores["plain"], "--response", "repose_angle", "--json"])
    assert plain["at_rest"] is None and not any("rest" in ln for ln in err)
    assert _ok(["rsm", BBD, *BBD_F, "--response", "repose_angle", "--json"])[0]["at_rest"] is None


def test_a_mean_of_one_valid_replicate_is_named(stores):
    base = ["rsm", stores["bbd"], "--response", "repose_angle", "--replicates", "mean", "--json"]
    d, err = _ok(base)
    assert d["single_pile_means"] == [9] and d["n_runs"] == 17
    line = [ln for ln in err if "--replicates mean" in ln]
    assert len(line) == 1 and "run(s) 9 " in line[0] and "single pile" in line[0], err
    only, err = _ok([*base, "--at-rest", "only"])
    # run 4: its pile at rest is its only valid one; run 7 (none at rest) left out
    assert only["single_pile_means"] == [4, 9] and only["n_runs"] == 16
    stack, err = _ok(["rsm", stores["bbd"], "--response", "repose_angle", "--missing", "drop", "--json"])
    assert stack["single_pile_means"] is None and not any("--replicates mean" in ln for ln in err)


def test_every_analysis_of_a_store_warns_and_carries_the_count(stores, tmp_path):
    pb = _store(PB, tmp_path / "pb.nc", unrested=[(3, 0)])
    scr = tmp_path / "screen.json"
    s, err = _ok(["screen", pb, *PB_F, "--response", "repose_angle", "--out", scr, "--json"])
    assert s["at_rest"]["not_at_rest"] == 1 and any("run 3 replicate 0 (1 of 2 piles)" in ln for ln in err), err
    assert json.loads(scr.read_text())["at_rest"] == s["at_rest"]
    s_only, err = _ok(["screen", pb, *PB_F, "--response", "repose_angle", "--at-rest", "only", "--json"])
    assert s_only["n_runs"] == 29 and s_only["at_rest"]["left_out"] == 1

    # design ascent: from the screening's JSON (passed on) and from the store itself
    a, _ = _ok(["design", "ascent", "--from", scr, "--top", "2", "--out", tmp_path / "a.csv", "--json"])
    assert a["at_rest"] == s["at_rest"]
    a2, err = _ok(["design", "ascent", "--from", pb, *PB_F, "--response", "repose_angle", "--top", "2",
                   "--at-rest", "only", "--out", tmp_path / "a2.csv", "--json"])
    assert a2["at_rest"]["left_out"] == 1 and any(ln.startswith("demcal design: warning:") for ln in err)

    path = _store(ASCENT, tmp_path / "path.nc", 0.1, unrested=[(2, 1)])
    b, err = _ok(["design", "bbd", "--from", path, "--response", "repose_angle", "--target", "25.34",
                  "--out", tmp_path / "b.csv", "--json"])
    assert b["at_rest"]["unrested"] == [{"run": 2, "replicate": 1}] and any("run 2 replicate 1" in ln for ln in err)

    c, err = _ok(["calibrate", stores["bbd"], "--response", "repose_angle", "--missing", "drop", "--surrogate",
                  "rsm", "--observed", "25.34", "--observed-sd", "1", *MCMC, "--json"])
    assert c["at_rest"]["not_at_rest"] == 3 and any("demcal calibrate: warning:" in ln and "never came to rest"
                                                    in ln for ln in err), err


def test_no_pile_at_rest_with_only_is_one_line(tmp_path):
    df = pd.read_csv(BBD, comment="#")
    dead = _store(BBD, tmp_path / "dead.nc", unrested=[(r, q) for r in df["run"] for q in (0, 1)])
    rc, _, err = _run(["rsm", dead, "--response", "repose_angle", "--at-rest", "only"])
    assert rc == 2 and "error: " in err.strip().splitlines()[-1] and "no pile came to rest" in err


# ----------------------------------------------------------------------------- 3. messages that named the wrong thing


def test_screen_on_a_box_behnken_names_the_factor_at_the_centre():
    msg = _bad(["screen", BBD, *BBD_F, "--response", "repose_angle"], "two-level design")
    # Table 5 run 1: friction_pw 0.30, friction_pp 0.42 (its centre), rolling_friction_pp 0.122
    assert "run 1 " in msg and "friction_pp = 0.42 at the centre" in msg
    assert "rolling_friction_pp = 0.122 is" not in msg.split("while")[0]


def test_screen_names_a_value_off_every_level(tmp_path):
    df = pd.read_csv(PB, comment="#")
    df.loc[df["run"] == 5, "density"] = 1000.0  # not 885, 1085 or 1285
    df.to_csv(tmp_path / "pb.csv", index=False)
    _bad(["screen", tmp_path / "pb.csv", *PB_F, "--response", "repose_angle"],
         "run 5 is neither", "density = 1000 is not at its low 885, high 1285 or centre 1085")


def test_missing_cells_name_the_run_ids_not_row_positions(tmp_path):
    # 15 runs (ids 1..15) x 2 replicates; the stacked table's 16th row is run 8, replicate 1
    s = _store(BBD, tmp_path / "s15.nc", runs=15, nan=[(8, 1)])
    msg = _bad(["rsm", s, "--response", "repose_angle"], "run 8 replicate 1")
    assert "16" not in msg
    df = pd.read_csv(BBD, comment="#").sample(frac=1.0, random_state=1)  # run ids out of row order
    df.loc[df["run"] == 12, "repose_angle"] = np.nan
    df.to_csv(tmp_path / "bbd.csv", index=False)
    assert "in run 12" in _bad(["rsm", tmp_path / "bbd.csv", *BBD_F, "--response", "repose_angle"], "run 12")


def test_calibrate_says_when_observations_is_a_runs_store(stores):
    _bad(["calibrate", stores["bbd"], "--response", "repose_angle", "--observations", stores["plain"], *MCMC],
         f"{stores['plain']} is a runs store (demcal simulate); --observations needs an observations file from "
         "demcal observe")


def test_printed_tables_leave_out_all_nan_columns():
    from inference.cli._common import text_table

    cols = [("run", "run", 5, "d"), ("geo", "geometric", 10, ".2f"), ("img", "image", 8, ".2f")]
    lines = text_table([{"run": 1, "geo": 25.0, "img": float("nan")}, {"run": 2, "geo": None, "img": None}],
                       cols, "(deg)")
    assert lines[0].split() == ["run", "geometric", "(deg)"] and "image" not in lines[0]
    assert lines[1].split() == ["1", "25.00"] and lines[2].split() == ["2", "nan"]  # a NaN cell of a kept column
    both = text_table([{"run": 1, "geo": 25.0, "img": np.float32(24.5)}], cols)
    assert both[0].split() == ["run", "geometric", "image"] and both[1].split() == ["1", "25.00", "24.50"]


def test_design_headers_say_deterministic_or_the_real_seed(tmp_path):
    a, _ = _ok(["design", "ascent", "--from", PB, *PB_F, "--response", "repose_angle", "--top", "2",
                "--out", tmp_path / "a.csv", "--json"])
    head = (tmp_path / "a.csv").read_text().splitlines()[0]
    assert a["seed"] is None and "deterministic" in head and "seed" not in head
    p, _ = _ok(["design", "pb", *PB_F[:6], "--seed", "3", "--out", tmp_path / "p.csv", "--json"])
    assert p["seed"] == 3 and ", seed 3," in (tmp_path / "p.csv").read_text().splitlines()[0]


def test_rsm_prints_the_stores_units_and_no_dash(stores):
    text, _ = _ok(["rsm", stores["plain"], "--response", "repose_angle"])
    lines = text.splitlines()
    assert lines[0] == "Quadratic response surface for 'repose_angle' (degree), 34 runs"
    assert "degree  Mean" in text
    factor_lines = [ln for ln in lines if re.match(r"  [A-C] = ", ln)]
    assert len(factor_lines) == 3 and not any(ln.rstrip().endswith("-") for ln in factor_lines)
    csv, _ = _ok(["rsm", BBD, *BBD_F, "--response", "repose_angle"])
    assert csv.splitlines()[0] == "Quadratic response surface for 'repose_angle', 17 runs"
    assert not any(ln.rstrip().endswith(" -") for ln in csv.splitlines() if re.match(r"  [A-C] = ", ln))
    assert _ok(["rsm", stores["plain"], "--response", "repose_angle", "--json"])[0]["response_units"] == "degree"


def test_calibrate_json_lists_every_file_written(tmp_path):
    out = tmp_path / "cal"
    d, _ = _ok(["calibrate", BBD, *BBD_F, "--response", "repose_angle", "--observed", "25.34", "--observed-sd",
                "1", "--surrogate", "rsm", *MCMC, "--out", out, "--json"])
    written = {str(p) for p in out.iterdir()}
    assert str(out / "comparison.md") in d["files"] and set(d["files"]) == written


# ----------------------------------------------------------------------------- 4. the README's examples


def _readme_command(name: str) -> list:
    """The README's ``demcal NAME ...`` example of the classical pipeline (backslash lines joined)."""
    text = README.read_text().split("### Classical pipeline", 1)[1].split("\n### ", 1)[0]
    block = re.search(r"```bash\n(.*?)```", text, re.S).group(1).replace("\\\n", " ")
    (line,) = [ln for ln in block.splitlines() if ln.startswith(f"demcal {name} ")]
    return shlex.split(line)[1:]


@pytest.mark.parametrize("name, table", [("screen", PB), ("rsm", BBD)])
def test_the_readme_analysis_examples_run(tmp_path, name, table):
    argv = _readme_command(name)
    assert "..." not in argv
    csv = tmp_path / argv[1]  # runs.csv / pb_runs.csv: the paper's table, as the README says
    csv.write_text(Path(table).read_text())
    d, _ = _ok([argv[0], csv, *argv[2:]])
    if name == "screen":
        assert len(d["effects"]) == 9 and d["significant"][:2] == ["friction_pp", "rolling_friction_pp"]
    else:
        assert d["optimum"]["predicted"] == pytest.approx(25.34, abs=1e-6)


def test_calibrate_reports_say_which_piles_never_came_to_rest(stores, tmp_path):
    out = tmp_path / "cal"
    d, err = _ok(["calibrate", stores["bbd"], "--response", "repose_angle", "--missing", "drop", "--surrogate", "rsm",
                  "--observed", "25.34", "--observed-sd", "1.0", "--walkers", "16", "--ensembles", "2",
                  "--max-steps", "400", "--out", str(out), "--json"])
    md = (out / "comparison.md").read_text()
    assert "3 of 34 piles" in md and "run 7 replicates 0, 1 (2 of 2 piles)" in md and "--at-rest all" in md
    import xarray as xr

    post = xr.open_dataset(out / "posterior.nc", group="posterior")
    assert json.loads(post.attrs["runs_piles"])["at_rest"]["not_at_rest"] == 3
    assert "3 of 34 piles" in post.attrs["runs_piles_note"]
    post.close()
