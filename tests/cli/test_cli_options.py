"""Every documented option of every demcal command is run at least once (issue #11): the options no other
test ran, each with an assertion on what it changes.

One real campaign (the cut-down tiny DEM, shared by the module) covers simulate's --replicates, --packing,
--seed, --carry into the store across a resume, and the progress bar's final line; the analysis options
run on small runs stores built from the bundled tables in the layout of ``demcal simulate --out``.
"""
from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pandas as pd
import pytest
import xarray as xr


from paper_factors import ASCENT, BBD, BBD_F, PB, PB_F, run_main  # noqa: E402
# the cut-down tiny DEM of tests/repose/test_repose_distributed.py: machinery, not physics
TINY = ["--preset", "tiny", "--no-image", *(f"--config={k}={v}" for k, v in
                                            dict(n_seeds=6, settle_time=0.004, rest_time=0.004, lift_speed=2.0,
                                                 chunk_steps=100).items())]
MCMC = ["--walkers", "16", "--ensembles", "2", "--max-steps", "200"]


_run = run_main


def _json(argv) -> dict:
    rc, out, err = _run(argv)
    assert rc == 0, err
    return json.loads(out)


def _bad(argv, msg) -> str:
    rc, _, err = _run(argv)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and msg in lines[0], (rc, lines)
    return lines[0]


# ----------------------------------------------------------------------------- simulate (one real campaign)


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """Three runs x 2 replicates, per-run packings from seed 5, two carried columns; the first call stores
    run 0 only (quiet), the second resumes with runs 1 and 2 and shows its progress."""
    d = tmp_path_factory.mktemp("campaign")
    rows = ["run,friction_pp,repose_angle,operator", "0,0.3,25.3,ann", "1,0.45,26.0,bob", "2,0.6,27.1,cy"]
    (d / "first.csv").write_text("\n".join(rows[:2]) + "\n")
    (d / "design.csv").write_text("\n".join(rows) + "\n")
    store = d / "runs.nc"
    base = ["simulate", *TINY, "--replicates", "2", "--packing", "per_run", "--seed", "5", "--batch-size", "1",
            "--carry", "repose_angle,operator", "--out", store, "--json"]
    first = _json([*base, "--design", d / "first.csv", "--quiet"])
    with xr.open_dataset(store) as ds:
        stored_first = ds.load()
    rc, out, err = _run([*base, "--design", d / "design.csv"])
    assert rc == 0, err
    return SimpleNamespace(dir=d, store=store, first=first, stored_first=stored_first,
                           out=json.loads(out), err=err)


def test_replicates_packing_and_seed(campaign):
    with xr.open_dataset(campaign.store) as ds:
        assert ds.sizes["replicate"] == 2 and ds["repose_angle"].dims == ("run", "replicate")
        # per_run: seed + 1000 * run + replicate (shared would give 5, 6 for every run)
        assert ds["packing_seed"].values.tolist() == [[5, 6], [1005, 1006], [2005, 2006]]
    assert all(sd is not None for sd in campaign.out["repose_angle_sd"])  # two replicates: an s.d. per run


def test_carried_columns_are_run_variables_kept_across_the_resume(campaign):
    assert campaign.first["carried_variables"] == {"repose_angle": "repose_angle_carried", "operator": "operator"}
    assert campaign.stored_first["repose_angle_carried"].values.tolist() == [25.3]
    with xr.open_dataset(campaign.store) as ds:
        assert ds["run"].values.tolist() == [0, 1, 2]
        assert ds["repose_angle_carried"].dims == ("run",)
        assert ds["repose_angle_carried"].values.tolist() == [25.3, 26.0, 27.1]
        assert ds["operator"].values.tolist() == ["ann", "bob", "cy"]
        assert ds["repose_angle_carried"].attrs["carried"] == "true" and ds["operator"].attrs["carried"] == "true"
        assert ds["repose_angle_carried"].attrs["design_column"] == "repose_angle"
        assert ds["repose_angle"].dims == ("run", "replicate") and "carried" not in ds["repose_angle"].attrs
        # the resume ran the new runs only (run 0 is the first call's)
        np.testing.assert_array_equal(ds["repose_angle"].sel(run=0), campaign.stored_first["repose_angle"].sel(run=0))
    assert campaign.out["batches_done"] == 2


def test_progress_final_line_is_printed_once(campaign):
    # the progress bar's updates; warnings (piles not at rest) may follow it on their own lines
    lines = [s.strip() for s in campaign.err.replace("\n", "\r").split("\r")
             if s.strip() and not s.startswith("demcal simulate: warning:")]
    assert lines, "no progress shown without --quiet"
    assert lines.count(lines[-1]) == 1, lines[-2:]
    assert "2/2" in lines[-1] and all("2/2" not in line for line in lines[:-1])


def test_screen_ignores_and_accepts_carried_columns(campaign):
    d = _json(["screen", campaign.store, "--response", "repose_angle", "--json"])
    assert list(d["factors"]) == ["friction_pp"] and d["n_runs"] == 6  # carried columns are not factors
    c = _json(["screen", campaign.store, "--response", "repose_angle_carried", "--json"])
    assert c["effects"]["friction_pp"]["effect"] == pytest.approx(27.1 - 25.3)
    m = _json(["screen", campaign.store, "--response", "repose_angle_carried", "--replicates", "mean", "--json"])
    assert m["n_runs"] == 3


def test_scheduler_address_is_the_campaign_client(campaign, monkeypatch):
    import jaxdem.campaigns.run

    seen = {}

    def fake_campaign(scenario, design, store, **kw):
        assert scenario == "lifted_cylinder"
        seen.update(kw)
        ds = xr.open_dataset(campaign.store).load()
        ds.attrs["campaign_status"] = json.dumps({"workers": {"tcp://10.0.0.9:40000": {"batches_done": 3}},
                                                  "batches_done": 3, "batches_failed": 0})
        return ds

    monkeypatch.setattr(jaxdem.campaigns.run, "run_campaign", fake_campaign)
    out = _json(["simulate", *TINY, "--design", campaign.dir / "design.csv", "--carry", "repose_angle,operator",
                 "--scheduler", "tcp://10.0.0.1:8786", "--quiet", "--json"])
    assert seen["client"] == "tcp://10.0.0.1:8786" and seen["workers"] is None
    assert list(out["workers"]) == ["tcp://10.0.0.9:40000"] and out["batches_done"] == 3


# ----------------------------------------------------------------------------- runs stores from the bundled tables


def _store(csv: Path, path: Path, spread, nan_runs=()) -> Path:
    """A runs store as demcal simulate writes it (parameters marked with their paper symbol, the angle per
    run and replicate: the table's value -/+ spread), plus a carried column."""
    df = pd.read_csv(csv, comment="#")
    spread = np.broadcast_to(np.asarray(spread, float), (len(df),))
    ang = df["repose_angle"].to_numpy()[:, None] + np.c_[-spread, spread]
    for r in nan_runs:
        ang[df["run"].to_numpy() == r] = np.nan
    ds = xr.Dataset({"repose_angle": (("run", "replicate"), ang, {"units": "degree"})},
                    coords={"run": df["run"].to_numpy(), "replicate": [0, 1]})
    for name in [c for c in df.columns if c not in ("run", "repose_angle")]:
        ds[name] = ("run", df[name].to_numpy(float), {"paper_symbol": name})
    ds["repose_angle_carried"] = ("run", df["repose_angle"].to_numpy(float), {"carried": "true"})
    ds.to_netcdf(path)
    return path


@pytest.fixture(scope="module")
def bbd_stores(tmp_path_factory):
    d = tmp_path_factory.mktemp("bbd")
    return SimpleNamespace(ok=_store(BBD, d / "bbd.nc", 0.2), nan=_store(BBD, d / "bbd_nan.nc", 0.2, nan_runs=[4]))


def test_rsm_replicates_missing_seed_and_carried(bbd_stores):
    csv = _json(["rsm", BBD, *BBD_F, "--response", "repose_angle", "--json"])
    stack = _json(["rsm", bbd_stores.ok, "--response", "repose_angle", "--json"])
    mean = _json(["rsm", bbd_stores.ok, "--response", "repose_angle", "--replicates", "mean", "--json"])
    names = [f["name"] for f in stack["factors"].values()]
    assert names == ["friction_pw", "friction_pp", "rolling_friction_pp"]  # not the carried column
    assert stack["n_runs"] == 34 and mean["n_runs"] == 17
    assert stack["pure_error"] != mean["pure_error"]
    carried = _json(["rsm", bbd_stores.ok, "--response", "repose_angle_carried", "--replicates", "mean", "--json"])
    for term, value in csv["coefficients"].items():
        assert carried["coefficients"][term] == pytest.approx(value, rel=1e-9, abs=1e-12)
    _bad(["rsm", bbd_stores.nan, "--response", "repose_angle"], "repose_angle")
    rc, out, err = _run(["rsm", bbd_stores.nan, "--response", "repose_angle", "--missing", "drop", "--json"])
    assert rc == 0 and json.loads(out)["n_runs"] == 32 and "left out 2 run(s)" in err and "[4, 4]" in err
    s3 = _json(["rsm", BBD, *BBD_F, "--response", "repose_angle", "--target", "25.34", "--seed", "3",
                "--starts", "5", "--json"])
    s0 = _json(["rsm", BBD, *BBD_F, "--response", "repose_angle", "--target", "25.34", "--starts", "5", "--json"])
    assert s3["seed"] == 3 and s0["seed"] == 0 and s3["optimum"]["natural"] != s0["optimum"]["natural"]


def test_screen_curvature_and_missing(tmp_path):
    pooled = _json(["screen", PB, *PB_F, "--response", "repose_angle", "--json"])
    sep = _json(["screen", PB, *PB_F, "--response", "repose_angle", "--curvature", "separate", "--json"])
    sources = lambda d: [row["source"] for row in d["anova"]]  # noqa: E731
    assert sep["curvature_mode"] == "separate" and "Curvature" in sources(sep) and "Curvature" not in sources(pooled)
    gap = _store(Path(PB), tmp_path / "pb_gap.nc", 0.2, nan_runs=[4])
    _bad(["screen", gap, *PB_F, "--response", "repose_angle"], "repose_angle")
    rc, out, err = _run(["screen", gap, *PB_F, "--response", "repose_angle", "--missing", "drop", "--json"])
    assert rc == 0 and json.loads(out)["n_runs"] == 28 and "left out 2 run(s)" in err


def test_calibrate_replicates_missing_quantity_kernel(bbd_stores, tmp_path):
    obs = tmp_path / "obs.nc"
    xr.Dataset({"silhouette_angle_mean": 25.34, "silhouette_angle_sd": 0.9, "silhouette_angle_n": 10}).to_netcdf(obs)
    base = ["calibrate", "--response", "repose_angle", "--surrogate", "rsm", *MCMC]
    _bad([*base, bbd_stores.ok, "--observations", obs], "has no 'repose_angle'")
    q = _json([*base, bbd_stores.ok, "--observations", obs, "--quantity", "silhouette_angle", "--json"])
    assert q["observation"]["mean"] == pytest.approx(25.34) and q["observation"]["sd"] == pytest.approx(0.9)
    assert q["observation"]["n"] == 10
    m = _json([*base, bbd_stores.ok, "--observations", obs, "--quantity", "silhouette_angle", "--replicates", "mean",
               "--json"])
    assert m["posterior"] != q["posterior"]  # the replicates' scatter is the RSM's pure error only when stacked
    obs_args = ["--observed", "25.34", "--observed-sd", "1"]
    _bad([*base, bbd_stores.nan, *obs_args], "repose_angle")
    rc, out, err = _run([*base, bbd_stores.nan, *obs_args, "--missing", "drop", "--json"])
    assert rc == 0 and "left out 2 run(s)" in err
    gp = ["calibrate", BBD, *BBD_F, "--response", "repose_angle", *obs_args, *MCMC, "--json"]
    default, matern = _json(gp), _json([*gp, "--kernel", "matern52"])
    assert matern["surrogate"] == "gp" and matern["posterior"] != default["posterior"]


def test_design_path_factor_replicates_missing(tmp_path):
    d = _json(["design", "ascent", "--from", PB, *PB_F, "--response", "repose_angle", "--path-factor", "friction_pp",
               "--steps", "3", "--out", tmp_path / "a.csv", "--json"])
    assert list(d["factors"]) == ["friction_pp"] and "rolling_friction_pp" in d["held"]
    # replicates chosen so that the stacked rows and the means are closest to 25.34 at different runs
    path = _store(ASCENT, tmp_path / "path.nc", [0.1, 0.1, 0.5, 0.73, 0.1, 0.1])
    bbd = ["design", "bbd", "--from", path, "--response", "repose_angle", "--target", "25.34"]
    mean = _json([*bbd, "--out", tmp_path / "m.csv", "--json"])  # default: the mean
    stack = _json([*bbd, "--replicates", "stack", "--out", tmp_path / "s.csv", "--json"])
    assert mean["factors"]["friction_pp"] == {"low": 0.36, "high": 0.48}  # the paper's box around run 3
    assert stack["factors"] != mean["factors"]
    gap = _store(ASCENT, tmp_path / "gap.nc", 0.1, nan_runs=[6])
    _bad([*bbd[:2], "--from", gap, *bbd[4:], "--out", tmp_path / "g.csv"], "repose_angle")
    rc, _, err = _run([*bbd[:2], "--from", gap, *bbd[4:], "--missing", "drop", "--out", tmp_path / "g.csv"])
    assert rc == 0 and "run [6]" in err and (tmp_path / "g.csv").exists()


# ----------------------------------------------------------------------------- measuring


def test_measure_photo_light_pile_scale_and_fit_band(tmp_path):
    from inference.observations.synthetic import synthetic_pile_image

    image = synthetic_pile_image(29, 34, seed_px=8, apex_radius=30, lighting=0.5, noise_sd=8, blur_sigma=1.5).image
    dark, light = tmp_path / "dark.png", tmp_path / "light.png"
    assert cv2.imwrite(str(dark), image) and cv2.imwrite(str(light), 255 - image)
    rc, _, err = _run(["measure-photo", light, "--json"])
    assert rc == 1 and "dark_pile" in err  # a bright pile is not found as a dark one
    lp = _json(["measure-photo", light, "--light-pile", "--json"])
    assert abs(lp["left"] - 29) < 0.5 and abs(lp["right"] - 34) < 0.5
    plain = _json(["measure-photo", dark, "--json"])
    scaled = _json(["measure-photo", dark, "--mm-per-pixel", "0.25", "--fit-band", "0.3", "0.7", "--json"])
    assert plain["height_mm"] is None and scaled["height_mm"] == pytest.approx(0.25 * scaled["height_px"])
    assert scaled["fit_band"] == [0.3, 0.7] and scaled["n_left"] < plain["n_left"]


def test_measure_pile_length_scale(tmp_path):
    piles = np.load(Path(__file__).resolve().parents[1] / "repose" / "data" / "reduced_piles.npz")
    pos, rad = piles["positions"][0].astype(float), piles["radii"][0].astype(float)

    def write(path, scale):
        path.write_text("x,y,z,radius\n" + "\n".join(f"{a!r},{b!r},{c!r},{d!r}" for (a, b, c), d in
                                                      zip((pos * scale).tolist(), (rad * scale).tolist())))
        return path

    fast = ["--format", "csv", "--center", "0,0", "--plate-radius", "0.07", "--slices", "4", "--views", "4",
            "--no-image", "--json"]
    m = _json(["measure-pile", write(tmp_path / "m.csv", 1.0), *fast])["piles"][0]
    mm = _json(["measure-pile", write(tmp_path / "mm.csv", 1e3), *fast, "--length-scale", "0.001"])["piles"][0]
    assert 12 < m["repose_angle"] < 35
    assert mm["repose_angle"] == pytest.approx(m["repose_angle"], abs=1e-6)
    assert mm["pile_height"] == pytest.approx(m["pile_height"], rel=1e-6) and m["pile_height"] < 0.05


# ----------------------------------------------------------------------------- reproduce


def test_reproduce_seed_no_plots_no_bayes(tmp_path):
    rc, out, _ = _run(["reproduce", "--out", tmp_path, "--seed", "7", "--no-plots", "--no-bayes"])
    assert rc == 0 and "compared numbers match" in out
    names = [p.name for p in tmp_path.iterdir()]
    assert not [n for n in names if n.endswith(".png") or n.startswith("bayes_")], names
    assert "Not part of this run" in (tmp_path / "report.md").read_text()
    with xr.open_dataset(tmp_path / "rsm_fit.nc") as ds:
        assert ds.attrs["seed"] == 7


def test_simulate_table_without_image_columns_and_with_piles_at_rest():
    # --no-image: the image and silhouette angles are NaN; the printed table leaves them out, says how many
    # piles of each run came to rest, and names the unrested piles on stderr
    rc, out, err = _run(["simulate", *TINY, "--set", "friction_pp=0.4", "--replicates", "2", "--quiet"])
    assert rc == 0, err
    head = [ln for ln in out.splitlines() if "angle (geom)" in ln][0]
    assert "image" not in head and "silhouette" not in head and "at rest" in head
    assert "nan" not in out
    row = out.splitlines()[out.splitlines().index(head) + 1].split()
    k, n = map(int, row[-1].split("/"))
    assert n == 2 and 0 <= k <= 2
    assert ("never came to rest" in err) == (k < 2)
