"""Designs: PB, BBD, steepest-ascent paths; compared as sets of rows."""
import numpy as np
import pytest

from surrogate import paper_data
from surrogate.coding import Factor, to_coded, to_natural, parse_factor
from surrogate.designs import (box_behnken, plackett_burman, rows_as_set, steepest_ascent_path,
                               steepest_path_from_gradient)


def test_coding_roundtrip():
    f = [Factor("a", 0.3, 0.34), Factor("b", 885, 1285)]
    x = np.array([[0.3, 885], [0.34, 1285], [0.32, 1085]])
    np.testing.assert_allclose(to_coded(x, f), [[-1, -1], [1, 1], [0, 0]], atol=1e-12)
    np.testing.assert_allclose(to_natural(to_coded(x, f), f), x)
    assert parse_factor("friction_pp:0.36:0.48") == Factor("friction_pp", 0.36, 0.48)
    for bad in ["x:1", "x:a:2", "x:2:1", ":1:2"]:
        with pytest.raises(ValueError):
            parse_factor(bad)


def test_plackett_burman_structure():
    f = [Factor(f"x{i}", 0, 1) for i in range(9)]
    d = plackett_burman(f, n_dummy=2, n_center=3, seed=5)
    assert d.sizes == {"run": 15, "factor": 11}
    assert list(d.factor.values[-2:]) == ["dummy_1", "dummy_2"]
    c = d.coded.values[~d.centre_point.values]
    assert c.shape == (12, 11)
    np.testing.assert_allclose(c.T @ c, 12 * np.eye(11))  # orthogonal, balanced
    assert np.all(c.sum(0) == 0) and int(d.centre_point.sum()) == 3
    assert d.attrs["seed"] == 5 and d.attrs["randomized"] == 1
    np.testing.assert_allclose(d.natural.values,
                               to_natural(d.coded.values, f + [Factor("d1", -1, 1), Factor("d2", -1, 1)]))


def test_randomisation_is_seeded_and_preserves_rows():
    f = [Factor(f"x{i}", 0, 1) for i in range(5)]
    a, b = plackett_burman(f, seed=11), plackett_burman(f, seed=11)
    c = plackett_burman(f, randomize=False)
    np.testing.assert_array_equal(a.coded.values, b.coded.values)
    assert rows_as_set(a.coded.values) == rows_as_set(c.coded.values)
    assert not np.array_equal(a.coded.values, c.coded.values)
    np.testing.assert_array_equal(c.coded.values[a.std_order.values - 1], a.coded.values)
    assert plackett_burman(f).attrs["seed"] >= 0  # drawn seed is recorded


def test_paper_pb_is_an_orthogonal_two_level_design():
    lv = paper_data.pb_levels_used()
    f = paper_data.factors_from_levels(lv)
    ds = paper_data.load_table2_pb()
    c = np.round(to_coded(np.column_stack([ds[x.name].values for x in f]), f), 1)
    fac = c[np.all(np.abs(c) == 1, axis=1)]
    assert fac.shape == (12, 11)
    np.testing.assert_allclose(fac.T @ fac, 12 * np.eye(11))


def test_box_behnken_matches_table5_as_set():
    f = paper_data.bbd_factors()
    d = box_behnken(f, n_center=5, seed=2023)
    t5 = paper_data.load_table5_bbd()
    c = to_coded(np.column_stack([t5[x.name].values for x in f]), f)
    assert rows_as_set(d.coded.values) == rows_as_set(c)
    assert rows_as_set(d.natural.values, 6) == rows_as_set(np.column_stack([t5[x.name].values for x in f]), 6)
    assert box_behnken([Factor(f"x{i}", 0, 1) for i in range(4)], n_center=3).sizes["run"] == 27
    with pytest.raises(ValueError, match="at least 3"):
        box_behnken(f[:2])


def test_equal_step_path_is_table4():
    f = [Factor("friction_pw", 0.28, 0.38), Factor("friction_pp", 0.30, 0.60),
         Factor("rolling_friction_pp", 0.05, 0.17)]
    p = steepest_ascent_path(f, 6)
    t4 = paper_data.load_table4_ascent()
    np.testing.assert_allclose(p.natural.values, np.column_stack([t4[x.name].values for x in f]), atol=1e-12)
    q = steepest_ascent_path(f, 6, directions=[1, -1, 1])
    np.testing.assert_allclose(q.natural.values[:, 1], t4["friction_pp"].values[::-1])


def test_gradient_path_montgomery_example():
    # Montgomery (Applied Statistics and Probability for Engineers, Example 14-11 / DOE Example 11-1):
    # first-order fit y = 40.44 + 0.775 x1 + 0.325 x2, time 35 +/- 5 min, temperature 155 +/- 5 F.
    # Published path: dx1 = 1 (5 min), dx2 = 0.325/0.775 = 0.42 (about 2 F) per step.
    f = [Factor("time", 30, 40, "min"), Factor("temp", 150, 160, "F")]
    p = steepest_path_from_gradient([0.775, 0.325], f, base_factor="time", step=1.0, n_steps=4)
    d = np.diff(p.coded.values, axis=0)
    np.testing.assert_allclose(d[:, 0], 1.0)
    np.testing.assert_allclose(d[:, 1], 0.42, atol=0.005)
    np.testing.assert_allclose(np.diff(p.natural.values, axis=0)[:, 1], 2.0, atol=0.1)


def test_gradient_path_unit_steps_and_target():
    f = [Factor("a", 0, 1), Factor("b", 0, 1)]
    p = steepest_path_from_gradient([3.0, 4.0], f, step=0.5, n_steps=3)
    np.testing.assert_allclose(p.coded.values, [[0, 0], [0.3, 0.4], [0.6, 0.8]])
    q = steepest_path_from_gradient([3.0, 4.0], f, step=0.5, n_steps=3, target=1.0, predicted_at_origin=2.0)
    assert q.attrs["direction"] == "descent"
    np.testing.assert_allclose(q.coded.values[-1], [-0.6, -0.8])
    r = steepest_path_from_gradient([3.0, 4.0], f, step=0.5, n_steps=10, clip=True)
    assert np.all(np.abs(r.coded.values) <= 1) and r.sizes["run"] == 3
    with pytest.raises(ValueError, match="zero"):
        steepest_path_from_gradient([0, 0], f)


def test_plackett_burman_n_runs():
    f = [Factor(f"x{i}", 0, 1) for i in range(7)]
    d = plackett_burman(f, n_runs=12, randomize=False)
    c = d.coded.values
    assert c.shape == (12, 7)
    np.testing.assert_allclose(c.T @ c, 12 * np.eye(7))
    assert plackett_burman(f, randomize=False).sizes["run"] == 8
    with pytest.raises(ValueError, match="multiple of 4"):
        plackett_burman(f, n_runs=10)
    with pytest.raises(ValueError, match="multiple of 4"):
        plackett_burman(f, n_runs=4)


def test_design_table_and_netcdf_roundtrip(tmp_path):
    import xarray as xr

    from surrogate.designs import design_table

    d = box_behnken(paper_data.bbd_factors(), n_center=5, seed=3)
    t = design_table(d)
    assert list(t.columns) == ["friction_pw", "friction_pp", "rolling_friction_pp", "std_order"]
    np.testing.assert_allclose(t[["friction_pw", "friction_pp", "rolling_friction_pp"]].to_numpy(), d.natural.values)
    d.to_netcdf(tmp_path / "d.nc")
    with xr.open_dataset(tmp_path / "d.nc") as back:
        np.testing.assert_allclose(back.coded.values, d.coded.values)
        assert back.attrs["seed"] == 3
