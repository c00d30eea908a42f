"""demcal measure-photo and demcal observe."""
import json

import numpy as np
import pytest
import xarray as xr

from inference.cli import main


def test_measure_photo_json_single(write_photo, capsys):
    path, pile = write_photo("one.png", 29, 34, seed=0)
    assert main(["measure-photo", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["file"] == str(path)
    assert abs(out["left"] - 29) < 0.5 and abs(out["right"] - 34) < 0.5
    assert out["mean"] == pytest.approx((out["left"] + out["right"]) / 2)
    assert 0.99 < out["fit_r2"] <= 1


def test_measure_photo_batch_with_failure(write_photo, tmp_path, capsys):
    paths = [str(write_photo(f"p{i}.png", 24 + 2 * i, 24 + 2 * i, seed=i)[0]) for i in range(2)]
    bad = tmp_path / "bad.png"
    import cv2

    cv2.imwrite(str(bad), np.full((120, 160), 255, np.uint8))  # an image without a pile: measured, fails
    rc = main(["measure-photo", paths[0], str(bad), paths[1], "--json", "--overlay", str(tmp_path / "ov.png"),
               "--out", str(tmp_path / "angles.nc")])
    cap = capsys.readouterr()
    assert rc == 1
    assert "bad.png" in cap.err
    out = json.loads(cap.out)
    assert [r["file"] for r in out["images"]] == [paths[0], str(bad), paths[1]]
    assert "error" in out["images"][1]
    assert out["summary"]["n"] == 2
    means = [out["images"][0]["mean"], out["images"][2]["mean"]]
    assert out["summary"]["mean"] == pytest.approx(np.mean(means))
    assert out["summary"]["std"] == pytest.approx(np.std(means, ddof=1))
    assert (tmp_path / "ov_p0.png").is_file() and (tmp_path / "ov_p1.png").is_file()
    ds = xr.load_dataset(tmp_path / "angles.nc")
    assert list(ds["file"].values) == [paths[0], paths[1]]
    assert np.allclose(ds["repose_angle"].values, means)
    assert "bad.png" in ds.attrs["failed_files"]


@pytest.mark.parametrize("content", [None, "not an image"])
def test_measure_photo_unreadable_file_exit_2(write_photo, tmp_path, capsys, content):
    good = str(write_photo("g.png", 30, 30, seed=1)[0])
    bad = tmp_path / "bad.png"
    if content is not None:
        bad.write_text(content)
    out = tmp_path / "angles.nc"
    assert main(["measure-photo", good, str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.png" in err[0] and not out.exists()


def test_measure_photo_out_unwritable_exit_2(write_photo, tmp_path, capsys):
    good = str(write_photo("g.png", 30, 30, seed=1)[0])
    (tmp_path / "file").write_text("")
    assert main(["measure-photo", good, "--out", str(tmp_path / "file" / "a.nc")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a file, not a folder" in err[0]


def test_measure_photo_text_and_options(write_photo, capsys):
    path, pile = write_photo("t.png", 30, 30, seed=1, tilt_deg=3)
    (x1, y1), (x2, y2) = pile.plate_line
    rc = main(["measure-photo", str(path), "--threshold", "110", "--reference-line",
               str(x1), str(y1), str(x2), str(y2), "--reference-length-mm", str(pile.plate_length_mm), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and abs(out["left"] - 30) < 0.5 and abs(out["right"] - 30) < 0.5
    assert out["threshold"] == 110 and out["mm_per_pixel"] == pytest.approx(pile.mm_per_pixel)
    assert main(["measure-photo", str(path)]) == 0
    assert "t.png" in capsys.readouterr().out


@pytest.mark.parametrize("opts", [["--fit-band", "0.9", "0.1"], ["--mm-per-pixel", "-2"],
                                  ["--reference-length-mm", "10"]])
def test_measure_photo_bad_options_exit_2(write_photo, capsys, opts):
    path, _ = write_photo("o.png", 30)
    assert main(["measure-photo", str(path), *opts]) == 2
    assert "error" in capsys.readouterr().err


def test_observe_paper_json_and_netcdf(tmp_path, capsys):
    out_nc = tmp_path / "obs.nc"
    assert main(["observe", "--paper", "--json", "--out", str(out_nc)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["repose_angle"]["mean"] == 25.34 and out["repose_angle"]["sd"] is None
    assert out["friction_pw"]["mean"] == 0.326 and out["shear_modulus"]["units"] == "Pa"
    ds = xr.load_dataset(out_nc)
    assert float(ds["friction_pp"]) == 0.493


def test_observe_csv_table(tmp_path, capsys):
    csv = tmp_path / "mine.csv"
    csv.write_text("quantity,value,units\nrepose_angle,26.0,deg\nrepose_angle,27.0,deg\n"
                   "tilt_angle_pw,45,deg\n")
    assert main(["observe", str(csv)]) == 0
    text = capsys.readouterr().out
    assert "repose_angle" in text and "26.5" in text and "friction_pw" in text
    assert main(["observe", str(csv), "--json", "--repose-angle-sd", "0.8"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["repose_angle"]["sd"] == 0.8 and out["friction_pw"]["mean"] == pytest.approx(1.0)


@pytest.mark.parametrize("argv", [["observe"], ["observe", "x.csv", "--paper"], ["observe", "missing.csv"]])
def test_observe_bad_input_exit_2(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert "demcal observe: error" in capsys.readouterr().err


def test_observe_with_photos(write_photo, capsys):
    paths = [str(write_photo(f"q{i}.png", 25 + i, 25 + i, seed=i)[0]) for i in range(2)]
    assert main(["observe", "--paper", "--photos", *paths, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["repose_angle"]["n"] == 2 and abs(out["repose_angle"]["mean"] - 25.5) < 0.4
    assert out["repose_angle"]["sd"] > 0 and out["friction_pw"]["mean"] == 0.326
