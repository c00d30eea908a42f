"""The lifted-cylinder scenario: parameters, packing, instability detection, and the `tiny` preset end to end
(one compiled simulation shared by the module; the CLI test reuses it)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr

from jaxdem.scenarios.lifted_cylinder.config import PRESETS, SETTLED_PACKING, fill_diameter, get_preset
from jaxdem.scenarios.base import find_unstable
from jaxdem.scenarios.lifted_cylinder import (
    DEFAULTS,
    PAPER_SYMBOLS,
    PARAMETERS,
    packing_seeds,
    remeasure_repose,
    generate_packing,
    simulate_repose,
    sphere_positions,
    validate_parameters,
)


def test_paper_symbols_map_to_names():
    assert PAPER_SYMBOLS["S5"] == "friction_pw"
    assert PAPER_SYMBOLS["S6"] == "friction_pp"
    assert PAPER_SYMBOLS["S7"] == "rolling_friction_pp"
    assert [PAPER_SYMBOLS[f"S{k}"] for k in (1, 2, 3, 4, 8, 9)] == [
        "poisson_ratio", "density", "youngs_modulus", "restitution_pp", "restitution_pw", "rolling_friction_pw"]
    assert DEFAULTS["density"] == 1085.0 and DEFAULTS["youngs_modulus"] == 29.8e6 and DEFAULTS["poisson_ratio"] == 0.481


def test_validate_parameters_names_bad_values():
    p = validate_parameters({"friction_pp": [0.3, 0.5]})
    assert p["friction_pp"].tolist() == [0.3, 0.5] and p["density"].tolist() == [1085.0, 1085.0]
    with pytest.raises(ValueError, match=r"restitution_pp=1\.5 is out of range: allowed \(0, 1\]"):
        validate_parameters({"restitution_pp": 1.5})
    with pytest.raises(ValueError, match="poisson_ratio"):
        validate_parameters({"poisson_ratio": 0.5})
    with pytest.raises(ValueError, match="unknown parameter"):
        validate_parameters({"friction": 0.3})
    with pytest.raises(ValueError, match="has 2 values but the batch has 3 runs"):
        validate_parameters({"friction_pp": [0.3, 0.4], "friction_pw": [0.1, 0.2, 0.3]})


def test_presets_geometry():
    # 2000 seeds fill a 100 mm cylinder ~1 mm deep; the paper preset's cylinder is filled ~1.5 diameters
    bulk = 2000 * 2.295e-9 / 0.55  # even at a dense 0.55 packing
    assert bulk / (np.pi * 0.05**2) < 1.2e-3
    settled = 2000 * 2.295e-9 / SETTLED_PACKING  # at the packing measured in jaxdem
    assert settled / (np.pi * 0.05**2) < 2.5e-3
    for name, n in (("paper", 2000), ("reduced", 250)):
        D = PRESETS[name].cylinder_diameter
        assert 1.3 < n * 2.295e-9 / SETTLED_PACKING / (np.pi * D**2 / 4) / D < 1.7, name
    assert PRESETS["paper_100mm"].cylinder_diameter == 0.1
    # the calibration scale (issue #20): the pile-scale study's 1000-seed scenario, the rest as reduced
    cal, red = PRESETS["calibration"], PRESETS["reduced"]
    assert cal.n_seeds == 1000 and cal.cylinder_diameter == 0.0189
    assert cal.replace(name="reduced", n_seeds=250, cylinder_diameter=red.cylinder_diameter) == red
    from inference.cli.simulate import PRESET_CHOICES

    assert set(PRESET_CHOICES) == set(PRESETS)  # demcal simulate --preset offers every preset
    assert abs(fill_diameter(2000, packing=0.55) - 0.0192) < 5e-4
    assert abs(fill_diameter(2000) - 0.0247) < 5e-4
    with pytest.raises(ValueError, match="unknown preset"):
        get_preset("huge")
    with pytest.raises(ValueError, match="dt_fraction"):
        get_preset("tiny", dt_fraction=2.0)


def test_packing_has_no_overlaps_and_stays_inside(cone_factory):
    from jaxdem.scenarios.lifted_cylinder.build import _template

    t = _template(get_preset("tiny"))  # the cached nine-sphere seed
    pk = generate_packing(30, t, 4e-3, seed=3)
    xs = sphere_positions(t.offsets, pk.positions, pk.quaternions, pk.scales)  # (n, k, 3)
    r = t.radii[None, :] * pk.scales[:, None]
    assert np.all(xs[..., 2] - r >= 0)
    assert np.all(np.hypot(xs[..., 0], xs[..., 1]) + r <= 4e-3 + 1e-12)
    c, rr = xs.reshape(-1, 3), r.ravel()
    owner = np.repeat(np.arange(30), t.n_spheres)
    d = np.linalg.norm(c[:, None] - c[None], axis=-1) - rr[:, None] - rr[None]
    other = owner[:, None] != owner[None]
    assert d[other].min() > 0
    assert np.allclose(np.linalg.norm(pk.quaternions, axis=1), 1)
    assert 0.85 <= pk.scales.min() and pk.scales.max() <= 1.15
    pk2 = generate_packing(30, t, 4e-3, seed=3)
    np.testing.assert_array_equal(pk.positions, pk2.positions)  # seeded


def _lowest_free_one_by_one(world, com, ok, ri, bound, placed_c, placed_r, rmax):
    """The reference: candidates one by one, lowest first, each against every placed sphere within reach."""
    order = np.nonzero(ok)[0]
    order = order[np.argsort(com[order, 2], kind="stable")]
    for j in order:
        d = placed_c - com[j]
        near = (d[:, 0] ** 2 + d[:, 1] ** 2 + d[:, 2] ** 2) < (bound + 2 * rmax) ** 2
        d2 = np.sum((world[j][:, None, :] - placed_c[near][None]) ** 2, axis=-1)
        if (d2 >= (ri[:, None] + placed_r[near][None, :]) ** 2).all():
            return int(j)
    return None


def test_lowest_free_candidate_is_the_one_by_one_choice():
    """The packing's all-candidates-at-once search (k-d tree) picks the candidate the one-by-one search
    picks, on dense random beds where most candidates overlap (and on an empty bed and no candidates)."""
    from jaxdem.scenarios.packing import _lowest_free

    rng = np.random.default_rng(5)
    k, r, bound, rmax = 9, 0.3e-3, 1.6e-3, 0.62e-3
    ri = np.full(k, r * 1.02)
    picks = []
    for trial in range(40):
        n = int(rng.integers(0, 3000))
        placed_c = rng.uniform(-6e-3, 6e-3, (n, 3))
        placed_r = rng.uniform(0.25e-3, 0.6e-3, n)
        com = rng.uniform(-6e-3, 6e-3, (64, 3))
        # the candidates' spheres lie within their bounding radius: |offset| <= bound - r_i
        u = rng.normal(size=(64, k, 3))
        off = u / np.linalg.norm(u, axis=-1, keepdims=True) * rng.uniform(0, bound - ri[0], (64, k, 1))
        world = com[:, None, :] + off
        ok = rng.uniform(size=64) < 0.9
        args = (world, com, ok, ri, bound, placed_c, placed_r, rmax)
        picks.append(_lowest_free(*args))
        assert picks[-1] == _lowest_free_one_by_one(*args), trial
    assert None in picks and any(p is not None for p in picks)  # both outcomes were exercised
    no_candidate = (world, com, np.zeros(64, bool), ri, bound, placed_c, placed_r, rmax)
    assert _lowest_free(*no_candidate) is None


def test_find_unstable():
    pos = np.zeros((3, 4, 3)) + 1e-3
    assert find_unstable(pos, np.ones(3), ke_max=10) == (None, None)
    p = pos.copy()
    p[1, 2, 0] = np.nan
    assert find_unstable(p)[0] == 1 and "NaN" in find_unstable(p)[1]
    p = pos.copy()
    p[2, 0, 2] = -1.0
    assert find_unstable(p, z_range=(-2e-3, 1.0))[0] == 2
    b, why = find_unstable(pos, np.array([1.0, 50.0, 1.0]), ke_max=10)
    assert b == 1 and "kinetic energy" in why


@pytest.fixture(scope="module")
def tiny_ds():
    return simulate_repose({}, preset="tiny", replicates=1, seed=0, progress=False)


def test_tiny_end_to_end_dataset(tiny_ds):
    ds = tiny_ds
    cfg = get_preset("tiny")
    assert ds.sizes["run"] == 1 and ds.sizes["replicate"] == 1
    for name in PARAMETERS:
        assert float(ds[name][0]) == DEFAULTS[name]
        assert "units" in ds[name].attrs
    assert int(ds["seeds_on_plate"][0, 0]) == cfg.n_seeds
    assert bool(ds["at_rest"][0, 0])
    assert 0 <= float(ds["final_kinetic_energy"][0, 0]) < 0.5 * cfg.n_seeds * 2.5e-6 * cfg.rest_speed**2
    assert np.isfinite(float(ds["repose_angle"][0, 0])) and 0 < float(ds["repose_angle"][0, 0]) < 90
    assert np.isfinite(float(ds["repose_angle_image"][0, 0]))
    assert float(ds["pile_height"][0, 0]) > 1e-3
    # the lift phase ran in full: the rim rose above the settled fill, which is at least as high as the pile
    assert float(ds["simulated_time"][0]) > (float(ds["pile_height"][0, 0]) + cfg.lift_clearance) / cfg.lift_speed
    assert ds["repose_angle"].attrs["units"] == "degree"
    assert json.loads(ds.attrs["config"])["name"] == "tiny"
    assert ds.attrs["dt"] > 0 and json.loads(ds.attrs["random_seeds"]) == [0]
    assert "jax" in json.loads(ds.attrs["versions"])
    assert ds.attrs["rolling_model"] == "edem" and ds.attrs["limit_normal_force"] == 0
    assert [p["name"] for p in json.loads(ds.attrs["phases"])] == ["settle", "lift", "rest"]
    assert 0 < float(ds["settle_end_time"][0]) < float(ds["lift_end_time"][0]) < float(ds["simulated_time"][0])
    # the levelled fill is below the highest seed's top, and more than a seed layer high
    top, level = float(ds["fill_height"][0, 0]), float(ds["fill_level"][0, 0])
    assert 0.5 * top < level <= top and ds["fill_level"].attrs["units"] == "m"


def test_tiny_cli_json_reproduces_the_api(tiny_ds, capsys, tmp_path):
    from inference.cli import main

    rc = main(["simulate", "--preset", "tiny", "--json", "--quiet"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["runs"] == 1 and out["replicates"] == 1 and out["wall_seconds"] > 0
    assert set(out) >= {"repose_angle", "repose_angle_image", "runs", "replicates", "wall_seconds"}
    # same packing, same program: the same pile
    assert out["repose_angle"][0] == pytest.approx(float(tiny_ds["repose_angle"][0, 0]), abs=1e-3)


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["--set", "friction_pp=-0.1"], "friction_pp"),
        (["--set", "frictionpp=0.3"], "not a parameter"),
        (["--set", "friction_pp"], "NAME=VALUE"),
        (["--set", "friction_pp=abc"], "not a number"),
        (["--replicates", "0"], "replicates"),
        (["--config", "nope=1"], "not a preset field"),
        (["--config", "dt_fraction=3"], "dt_fraction"),
        (["--design", "/nonexistent/design.csv"], "design"),
    ],
)
def test_cli_bad_input_exits_2(argv, msg, capsys):
    from inference.cli import main

    assert main(["simulate", "--preset", "tiny", "--quiet", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and msg in err


def test_tiny_campaign_via_cli_resumes(tiny_ds, capsys, tmp_path):
    """--out: each batch stored; a longer design resumes (only the new run is simulated); a re-run skips all."""
    import time

    from inference.cli import main

    store = tmp_path / "runs.nc"
    d1 = tmp_path / "d1.csv"
    d1.write_text(f"friction_pp\n{DEFAULTS['friction_pp']}\n")
    d2 = tmp_path / "d2.csv"
    d2.write_text(f"friction_pp\n{DEFAULTS['friction_pp']}\n0.6\n")
    base = ["simulate", "--preset", "tiny", "--quiet", "--json", "--batch-size", "1", "--out", str(store)]
    assert main([*base, "--design", str(d1)]) == 0
    out1 = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out1["repose_angle"][0] == pytest.approx(float(tiny_ds["repose_angle"][0, 0]), abs=1e-3)
    assert main([*base, "--design", str(d2)]) == 0
    out2 = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out2["runs"] == 2 and out2["repose_angle"][0] == out1["repose_angle"][0]
    t0 = time.perf_counter()
    assert main([*base, "--design", str(d2)]) == 0
    assert time.perf_counter() - t0 < 5.0  # nothing left to simulate
    out3 = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out3["repose_angle"] == out2["repose_angle"]
    with xr.open_dataset(store) as ds:
        assert ds["run"].values.tolist() == [0, 1]
        assert ds["friction_pp"].values.tolist() == [DEFAULTS["friction_pp"], 0.6]
        assert ds.attrs["preset"] == "tiny" and "campaign_config" in ds.attrs


def test_tiny_stores_final_piles_and_remeasures_them(tiny_ds):
    ds = tiny_ds
    cfg = get_preset("tiny")
    n_spheres = ds.sizes["sphere"]
    assert ds["final_sphere_position"].shape == (1, 1, n_spheres, 3)
    assert ds["final_sphere_position"].attrs["units"] == "m"
    assert n_spheres == 9 * cfg.n_seeds and float(ds["sphere_radius"].min()) > 0
    again = remeasure_repose(ds)
    for name in ("repose_angle", "repose_angle_image", "repose_angle_silhouette"):
        assert float(again[name][0, 0]) == pytest.approx(float(ds[name][0, 0]), abs=1e-3)
    one_slice = remeasure_repose(ds, n_slices=1, measure_image=False)
    assert one_slice["repose_angle"].shape == (1, 1) and np.isnan(float(one_slice["repose_angle_image"][0, 0]))
    assert json.loads(one_slice.attrs["measurement"])["n_slices"] == 1
    with pytest.raises(ValueError, match="final_sphere_position"):
        remeasure_repose(ds.drop_vars("final_sphere_position"))


def test_packing_seeds_shared_and_per_run():
    assert packing_seeds([0, 1, 2], 2, seed=5) == [5, 6, 5, 6, 5, 6]
    per = packing_seeds([3, 7], 2, seed=5, packing="per_run")
    assert per == [3005, 3006, 7005, 7006]
    # independent of batching: run 7 gets the same seeds alone
    assert packing_seeds([7], 2, seed=5, packing="per_run") == per[2:]
    with pytest.raises(ValueError, match="packing"):
        packing_seeds([0], 1, packing="fresh")
    with pytest.raises(ValueError, match="replicates"):
        packing_seeds([0], 1001, packing="per_run")
