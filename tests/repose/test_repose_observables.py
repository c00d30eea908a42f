"""Every observable of a lifted-cylinder run in its Dataset, with units (issue #20 part 1): the bulk density
of the settled fill, the discharge curve and its heights, the pile's flanks, height and base radius, the
process CPU time; the discharge sampling leaves the physics bit-identical; `demcal measure-pile` reports what
a final pile allows and says what it cannot give."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from jaxdem.measure.fill import (bulk_density, discharge_curve, discharge_height, lift_grid,
                                 outside_fraction)
from jaxdem.measure.pile import PILE_UNITS, repose_angle
from jaxdem.scenarios.base import ProtocolBatch, run_protocol
from jaxdem.scenarios.lifted_cylinder import build_scenario, get_preset, phase_protocol, simulate_repose
from jaxdem.scenarios.lifted_cylinder.build import DISCHARGE_STEP

# ---------------------------------------------------------------------------------------------------
# jaxdem.measure.fill on made-up numbers
# ---------------------------------------------------------------------------------------------------


def test_outside_fraction_is_the_mass_share_beyond_the_radius():
    rng = np.random.default_rng(3)
    c = rng.uniform(-0.01, 0.01, (2, 50, 3))
    m = rng.uniform(1.0, 2.0, (2, 50))
    r = 0.006
    out = np.hypot(c[..., 0], c[..., 1]) > r
    np.testing.assert_allclose(outside_fraction(c, m, r), (m * out).sum(1) / m.sum(1))
    assert outside_fraction(c, m, 1.0).tolist() == [0.0, 0.0]
    # the axis may be elsewhere
    shifted = c + np.array([0.1, -0.2, 0.0])
    np.testing.assert_allclose(outside_fraction(shifted, m, r, axis=(0.1, -0.2)), outside_fraction(c, m, r))


def test_bulk_density_is_mass_over_cylinder_volume():
    D, h, m = 0.0123, np.array([0.018, 0.02]), np.array([6e-4, 6.1e-4])
    np.testing.assert_allclose(bulk_density(m, D, h), m / (math.pi * D**2 / 4 * h))
    assert np.isnan(bulk_density(1.0, D, 0.0))


def test_discharge_curve_and_heights():
    grid = lift_grid(0.0105, 1e-3)
    assert len(grid) == 11 and grid[-1] == 0.01 and np.all(np.diff(grid) > 0)
    assert lift_grid(0.003, 1e-3).tolist() == [0.0, 0.001, 0.002, 0.003]
    # two copies sampled every 0.7 mm during the lift (up to 7 mm), then three rest samples at 7 mm
    h_lift = np.arange(11) * 0.7e-3
    f1 = np.clip(h_lift / 6e-3, 0, 1) * 0.8          # reaches its final 0.8 during the lift
    f2 = np.clip(h_lift / 7e-3, 0, 1) * 0.5          # 0.5 at the lift's end, 0.6 after the rest
    h = np.r_[h_lift, [7e-3] * 3]
    f = np.c_[np.r_[f1, [0.8] * 3], np.r_[f2, 0.55, 0.6, 0.6]]
    curve = discharge_curve(h_lift, np.c_[f1, f2], lift_grid(h_lift[-1], 1e-3))
    np.testing.assert_allclose(curve[0], np.interp(np.arange(8) * 1e-3, h_lift, f1))
    final = f[-1]
    h50 = discharge_height(h, f, final, 0.5)
    np.testing.assert_allclose(h50[0], 0.5 * 6e-3, rtol=1e-9)   # linear in the lift: exact
    np.testing.assert_allclose(h50[1], 0.3 / 0.5 * 7e-3, rtol=1e-9)
    h90 = discharge_height(h, f, final, 0.9)
    np.testing.assert_allclose(h90[0], 0.9 * 6e-3, rtol=1e-9)
    assert h90[1] == 7e-3  # 0.54 reached only in the rest phase: the final lift height
    assert np.isnan(discharge_height(h, np.zeros_like(f), np.zeros(2), 0.5)).all()
    # the curve is NaN above the last sample
    assert np.isnan(discharge_curve(h_lift, np.c_[f1, f2], [0.0, 0.008])[:, 1]).all()


def test_base_radius_of_a_cone(cone_factory):
    for angle, base in ((25.0, 20e-3), (35.0, 12e-3)):
        pos, rad = cone_factory(angle, base_radius=base, seed=1)
        g = repose_angle(pos, rad, n_slices=6)
        assert g.base_radius == pytest.approx(base, rel=0.05)
        # the height and base radius are tied to the angle by the cone's geometry
        assert g.height == pytest.approx(g.base_radius * math.tan(math.radians(g.mean)), rel=0.15)


# ---------------------------------------------------------------------------------------------------
# the tiny run
# ---------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_run():
    cfg = get_preset("tiny")
    params = {"friction_pp": np.array([0.3, 0.6])}
    # one vmapped batch (its lift runs until the rim clears the batch's highest fill: the checks below say so);
    # groups of copies are tests/repose/test_repose_groups.py's
    ds = simulate_repose(params, preset=cfg, replicates=1, seed=4, progress=False, packing="per_run",
                         copies_per_program=None)
    return cfg, params, ds


def test_every_observable_has_units(tiny_run):
    _, _, ds = tiny_run
    need = ("bulk_density", "seed_mass", "fill_level", "fill_height", "discharge_fraction", "outside_fraction",
            "outside_fraction_lift_end", "discharge_height_50", "discharge_height_90", "final_lift_height",
            "pile_height", "pile_base_radius", "repose_angle_left", "repose_angle_right", "cpu_seconds",
            "wall_seconds", "seeds_on_plate")
    assert set(need) <= set(ds.data_vars)
    unitless = {"at_rest", "packing_seed"}  # a flag and a random seed: not quantities
    lacking = [v for v in ds.data_vars if v not in unitless and "units" not in ds[v].attrs]
    assert lacking == []
    assert ds["lift_height"].attrs["units"] == "m"
    assert ds["bulk_density"].attrs["units"] == "kg m-3" and ds["discharge_fraction"].attrs["units"] == "1"
    for name, units in PILE_UNITS.items():
        assert ds[name].attrs["units"] == units
    assert "description" in ds["bulk_density"].attrs and "fill_level" in ds["bulk_density"].attrs["description"]


def test_bulk_density_is_stored_and_the_lab_agrees(tiny_run):
    from inference.virtual.lab import settled_bulk_density

    cfg, _, ds = tiny_run
    rho = ds["bulk_density"].values
    D = cfg.cylinder_diameter
    np.testing.assert_allclose(rho, ds["seed_mass"].values / (math.pi * D**2 / 4 * ds["fill_level"].values))
    assert np.all((rho > 0) & (rho < float(ds["density"][0])))  # a loose fill: below the seeds' density
    stored = settled_bulk_density(ds)
    assert stored.attrs["source"] == "stored by jaxdem"
    derived = settled_bulk_density(ds.drop_vars("bulk_density"))  # an old store: from the heights and piles
    assert derived.attrs["fill_height_used"] == "fill_level"
    np.testing.assert_allclose(stored.values, derived.values, rtol=1e-5)


def test_discharge_curve_on_the_fixed_grid(tiny_run):
    cfg, _, ds = tiny_run
    h = ds["lift_height"].values
    np.testing.assert_allclose(np.diff(h), DISCHARGE_STEP, rtol=1e-6)
    # lift height = lift_speed x time since the lift began, to the end of the run (the rest included)
    since_lift = float(ds["simulated_time"][0] - ds["settle_end_time"][0])
    assert h[0] == 0 and since_lift * cfg.lift_speed - DISCHARGE_STEP - 1e-6 <= h[-1] <= since_lift * cfg.lift_speed
    # the lift ran until the rim was lift_clearance above the highest fill of the batch
    H = float(ds["final_lift_height"][0])
    assert H == pytest.approx(float(ds["fill_height"].max()) + cfg.lift_clearance,
                              abs=cfg.lift_speed * float(ds.attrs["dt"]) * 1.01)
    f = ds["discharge_fraction"].values
    assert np.all((f >= 0) & (f <= 1)) and np.all(f[..., 0] == 0)  # all inside the cylinder before the lift
    at_lift_end = np.array([np.interp(H, h, c) for c in f.reshape(-1, len(h))]).reshape(f.shape[:2])
    np.testing.assert_allclose(at_lift_end, ds["outside_fraction_lift_end"].values, atol=0.1)
    final = ds["outside_fraction"].values
    assert np.all(final > 0)
    np.testing.assert_allclose(f[..., -1], final, atol=0.05)  # the curve ends at the final pile
    h50, h90 = ds["discharge_height_50"].values, ds["discharge_height_90"].values
    assert np.all((0 < h50) & (h50 <= h90) & (h90 <= h[-1] + DISCHARGE_STEP))
    # where the stored curve first reaches the share of the final outside fraction (grid resolution)
    for share, hq in ((0.5, h50), (0.9, h90)):
        for i in range(ds.sizes["run"]):
            k = int(np.argmax(f[i, 0] >= share * final[i, 0]))
            assert h[k] - DISCHARGE_STEP - 1e-9 <= hq[i, 0] <= h[k] + DISCHARGE_STEP + 1e-9


def test_pile_shape_and_cost(tiny_run):
    _, _, ds = tiny_run
    ok = np.isfinite(ds["repose_angle"].values)
    assert ok.any()
    assert np.all(ds["pile_base_radius"].values[ok] > 0)
    assert np.all(ds["cpu_seconds"].values > 0) and ds.attrs["batch_cpu_seconds"] > 0
    np.testing.assert_allclose(ds["cpu_seconds"].sum(), ds.attrs["batch_cpu_seconds"])


def test_discharge_sampling_leaves_the_physics_bit_identical(tiny_run):
    """The lift's sub-chunks (at most DISCHARGE_STEP of lift apart) give the state of whole chunks."""
    cfg, params, ds = tiny_run
    runs = {}
    for how in ("sampled", "plain"):
        scn = build_scenario(cfg, params, replicates=1, seed=4, packing="per_run")
        if how == "plain":
            scn.advance = lambda state, p, n, phase, scn=scn: ProtocolBatch.advance(scn, state, p, n, phase)
        state, _, _ = run_protocol(scn, phase_protocol(cfg), progress=False)
        runs[how] = (np.asarray(state.pos), scn)
    np.testing.assert_array_equal(runs["sampled"][0], runs["plain"][0])
    scn = runs["sampled"][1]
    h = np.array([s[2] for s in scn.samples])
    assert h[0] == 0 and np.all(np.diff(h) > 0) and np.all(np.diff(h) <= DISCHARGE_STEP * (1 + 1e-6))
    chunk_lift = cfg.chunk_steps * scn.dt * cfg.lift_speed
    assert len(h) > h[-1] / chunk_lift + 1  # finer than the chunks (tiny: ~2 mm of lift a chunk)
    # during the lift the lift height is the rim's height
    lift = [s for s in scn.samples if s[0] == "lift"]
    np.testing.assert_allclose([s[2] for s in lift], [s[3] for s in lift], atol=1e-5)  # the rim: float32 sums
    # the same final piles as simulate_repose's
    np.testing.assert_allclose(
        np.asarray(scn.sim.sphere_positions(state)).reshape(ds["final_sphere_position"].shape),
        ds["final_sphere_position"].values, atol=1e-6)


# ---------------------------------------------------------------------------------------------------
# demcal measure-pile
# ---------------------------------------------------------------------------------------------------


def test_measure_pile_reports_shape_and_what_it_cannot(cone_factory, tmp_path, capsys):
    import xarray as xr

    from inference.cli import main

    pos, rad = cone_factory(30.0, base_radius=15e-3, seed=2)
    f = tmp_path / "pile.csv"
    f.write_text("x,y,z,radius\n" + "\n".join(f"{a},{b},{c},{r}" for (a, b, c), r in zip(pos, rad)))
    assert main(["measure-pile", str(f), "--slices", "4", "--no-image", "--json", "--out",
                 str(tmp_path / "p.nc")]) == 0
    out = json.loads(capsys.readouterr().out)
    rec = out["piles"][0]
    assert rec["pile_base_radius"] == pytest.approx(15e-3, rel=0.05)
    assert rec["pile_height"] > 0 and rec["spheres_on_plate"] == len(rad)
    assert {"repose_angle_left", "repose_angle_right"} <= set(rec)
    assert {"bulk_density", "discharge_fraction"} <= set(out["not_measurable"])
    assert out["summary"]["pile_base_radius"]["n"] == 1
    with xr.open_dataset(tmp_path / "p.nc") as ds:
        assert ds["pile_base_radius"].attrs["units"] == "m" and ds["pile_height"].attrs["units"] == "m"
        assert ds["repose_angle_left"].attrs["units"] == "degree"
    assert main(["measure-pile", str(f), "--slices", "4", "--no-image"]) == 0
    text = capsys.readouterr().out
    assert "base r mm" in text and "bulk_density" in text


def test_the_new_observables_are_responses_of_a_runs_store(tiny_run, tmp_path):
    """screen / rsm / calibrate read any (run, replicate) variable as --response (surrogate.runs.runs_table)."""
    from inference.cli._common import read_runs

    _, _, ds = tiny_run
    p = tmp_path / "runs.nc"
    ds.to_netcdf(p)
    df = read_runs(str(p), "stack", response="bulk_density")
    assert {"bulk_density", "discharge_height_50", "discharge_height_90", "pile_base_radius", "outside_fraction",
            "cpu_seconds"} <= set(df.columns)
    assert "discharge_fraction" not in df.columns  # the curve (lift_height dim) is not a response
    assert df.attrs["units"]["bulk_density"] == "kg m-3" and df.attrs["units"]["discharge_height_50"] == "m"
    np.testing.assert_allclose(df.sort_values(["run", "replicate"])["bulk_density"],
                               ds["bulk_density"].values.ravel())


def test_an_overflow_inside_a_sampled_chunk_reruns_it_as_one_chunk():
    """If the neighbour list regrows inside the sub-chunks, the chunk is run again whole from its start with
    the configuration it started with (as the default advance would), and only its end is sampled."""
    from types import SimpleNamespace

    from jaxdem.scenarios.lifted_cylinder.build import LiftedCylinderBatch

    def state_at(step):
        return SimpleNamespace(step=np.array([step]), pos=np.zeros((1, 2, 3)), wall_offset=np.zeros((1, 2, 3)))

    class Sim:
        config, calls = "small", []

        def run(self, state, params, n_steps, chunk, callback=None):
            self.calls.append((self.config, int(state.step[0]), n_steps, chunk))
            done = int(state.step[0])
            for k in range(0, n_steps, chunk):
                if callback is not None:
                    callback(state_at(done + min(k + chunk, n_steps)))
            if chunk < n_steps:
                self.config = "grown"  # an overflow regrew the list inside the chunk
            return state_at(done + n_steps)

    scn = LiftedCylinderBatch.__new__(LiftedCylinderBatch)
    scn.sim, scn.dt, scn.cfg, scn.fill = Sim(), 2e-5, get_preset("tiny"), {"top": np.zeros(1)}
    scn.bodies = SimpleNamespace(volume=np.ones((1, 2)))
    scn.samples = []
    scn.record(state_at(100), "lift")
    phase = phase_protocol(scn.cfg)[1]
    new = scn.advance(state_at(100), None, 500, phase)
    assert int(new.step[0]) == 600
    # sub-chunked first (pieces of at most 1 mm of lift), then the whole chunk again from step 100 with "small"
    pieces = math.ceil(500 * scn.cfg.lift_speed * scn.dt / DISCHARGE_STEP - 1e-9)
    assert pieces > 1
    assert Sim.calls == [("small", 100, 500, math.ceil(500 / pieces)), ("small", 100, 500, 500)]
    assert [s[1] for s in scn.samples] == [100, 600]
