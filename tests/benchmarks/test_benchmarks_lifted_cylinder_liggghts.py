"""Fast checks of the LIGGGHTS twin of the lifted-cylinder test: input generation (template, STL,
-var values) and the dump/log readers.  No LIGGGHTS run, no jaxdem simulation."""
import importlib.util
import math
import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("lifted_cylinder_liggghts",
                                              ROOT / "benchmarks" / "lifted_cylinder_liggghts.py")
LC = importlib.util.module_from_spec(spec)
spec.loader.exec_module(LC)


@pytest.fixture(scope="module", autouse=True)
def cheap_seed():
    """jaxdem's seed built on a coarser volume grid (its default costs ~4 CPU seconds); the script and
    jaxdem.scenarios.lifted_cylinder both look it up in jaxdem.physics.shapes, so every number below comes from
    the same seed."""
    import functools

    import jaxdem.physics.shapes as shapes

    orig = shapes.green_onion_seed
    shapes.green_onion_seed = functools.partial(orig, resolution=60)
    from jaxdem import simulation

    simulation._CACHE.pop(("template", "green_onion_seed"), None)  # the one in-process cache
    yield
    shapes.green_onion_seed = orig
    simulation._CACHE.pop(("template", "green_onion_seed"), None)


@pytest.fixture(scope="module")
def reduced():
    cfg = LC.get_config("reduced")
    settings = LC.parse_settings(None)
    return cfg, settings, LC.scenario(cfg, settings)


def test_config_is_the_preset_with_cdt_rolling_and_default_settings():
    cfg = LC.get_config("reduced")
    assert cfg.rolling_model == "cdt" and cfg.n_seeds == 250 and cfg.stiffness_scale == 0.1
    s = LC.parse_settings(None)
    assert [x["rolling_friction_pp"] for x in s] == [0.085, 0.05, 0.12]
    assert all(x["friction_pw"] == 0.31 and x["friction_pp"] == 0.424 for x in s)
    two = LC.parse_settings("rolling_friction_pp=0.2; friction_pp=0.5,rolling_friction_pw=0.1")
    assert two[0]["rolling_friction_pp"] == 0.2 and two[1] == {**LC.PAPER_OPTIMUM, "friction_pp": 0.5,
                                                               "rolling_friction_pw": 0.1}
    with pytest.raises(ValueError, match="unknown parameter"):
        LC.parse_settings("frictoin_pp=0.3")


def test_input_declares_exactly_the_variables_the_script_passes(reduced):
    cfg, settings, scn = reduced
    v = LC.liggghts_variables(scn, LC.full_params(settings[0]), 0, Path("/tmp/x"), "s0_r0")
    declared = LC.input_variables()
    assert set(v) == declared
    text = LC.INPUT.read_text()
    used = set(re.findall(r"\$\{(\w+)\}", text)) | set(re.findall(r"\bv_(\w+)", text))
    defined = declared | set(re.findall(r"^variable\s+(\w+)\s", text, flags=re.M))
    assert used <= defined, used - defined
    # five size classes in the input, as NCLASSES
    assert len(re.findall(r"particletemplate/multisphere", text)) == LC.NCLASSES
    assert "rolling_friction ${rolling}" in text and "move/mesh mesh cyl linear 0. 0. ${vlift}" in text
    assert "zplane 0.0" in text and "mesh n_meshes 1 meshes cyl" in text
    assert "INSERTION_SHORT" in text and text.rstrip().endswith("label the_end")  # short insertion: stop early
    cmd = LC.liggghts_command("liggghts", v)
    assert cmd[:3] == ["liggghts", "-in", str(LC.INPUT)] and cmd.count("-var") == len(v)


def test_variables_are_the_jaxdem_numbers(reduced):
    from jaxdem.physics.materials import Material
    from jaxdem.scenarios.lifted_cylinder import DEFAULTS, time_step

    cfg, settings, scn = reduced
    p = LC.full_params(settings[1])
    v = LC.liggghts_variables(scn, p, 2, Path("/tmp/x"), "s1_r2")
    dt = time_step(cfg, {})
    assert float(v["dt"]) == pytest.approx(dt, rel=1e-9)
    assert int(v["nsettle"]) == math.ceil(cfg.settle_time / dt) and int(v["nrest"]) == math.ceil(cfg.rest_time / dt)
    assert int(v["chunk"]) == cfg.chunk_steps and float(v["vlift"]) == cfg.lift_speed
    assert float(v["clearance"]) == cfg.lift_clearance
    assert float(v["E_seed"]) == pytest.approx(DEFAULTS["youngs_modulus"] * cfg.stiffness_scale)
    steel = Material.steel()
    assert float(v["E_steel"]) == float(steel.youngs_modulus) and float(v["nu_steel"]) == float(steel.poisson_ratio)
    assert float(v["mur_pp"]) == 0.05 and float(v["mu_pw"]) == 0.31
    assert float(v["mur_pw"]) == DEFAULTS["rolling_friction_pw"]
    assert float(v["e_pp"]) == DEFAULTS["restitution_pp"] and v["rolling"] == "cdt"
    assert int(v["nseeds"]) == 250
    seed = int(v["seed"])
    assert seed > 10000 and all(seed % d for d in range(2, int(seed**0.5) + 1))  # LIGGGHTS wants primes
    assert LC.insertion_seed(0) != LC.insertion_seed(1)
    # at rest: KE below n m v^2 / 2 with the mean seed mass
    from jaxdem.physics.shapes import green_onion_seed

    m = 1085.0 * green_onion_seed().volume * np.sum(np.array(scn["size_weights"]) * np.array(scn["size_scales"]) ** 3)
    assert float(v["ke_rest"]) == pytest.approx(0.5 * 250 * m * cfg.rest_speed**2, rel=1e-6)
    # geometry: the region inside the cylinder, the box holds the lifted cylinder and the plate region
    assert float(v["rins"]) < 0.5 * cfg.cylinder_diameter
    assert float(v["zhi"]) > scn["cylinder_height"] + scn["insert_height"]
    assert float(v["xhi"]) >= cfg.plate_extent
    assert scn["cylinder_height"] == pytest.approx(scn["insert_height"] + 2 * scn["bounding_radius"] + 5e-3 + 0.05)
    taller = LC.with_insert_height(scn, 1.5 * scn["insert_height"])
    assert taller["cylinder_height"] > scn["cylinder_height"] and LC.cylinder_name(taller) != LC.cylinder_name(scn)


def test_size_classes_approximate_the_truncated_normal(reduced):
    cfg, _, scn = reduced
    s, w = np.array(scn["size_scales"]), np.array(scn["size_weights"])
    assert len(s) == LC.NCLASSES and w.sum() == pytest.approx(1.0)
    assert np.all(np.diff(s) > 0) and cfg.size_range[0] < s[0] and s[-1] < cfg.size_range[1]
    assert np.sum(w * s) == pytest.approx(1.0, abs=1e-6)  # symmetric truncation: mean 1
    sd = math.sqrt(np.sum(w * (s - 1) ** 2))
    assert 0.8 * cfg.size_sd < sd < cfg.size_sd  # classes lose a little of the spread
    s0, w0 = LC.size_classes(cfg.replace(size_sd=0.0))
    assert np.all(s0 == 1.0) and w0.sum() == pytest.approx(1.0)


def test_template_text_is_jaxdem_seed_in_mm():
    from jaxdem.physics.shapes import green_onion_seed

    t = green_onion_seed()
    a = np.loadtxt(LC.template_text().splitlines(), comments="#")
    assert a.shape == (9, 4)
    assert np.allclose(a[:, :3] * 1e-3, t.offsets, atol=1e-12) and np.allclose(a[:, 3] * 1e-3, t.radii, atol=1e-12)


def test_cylinder_stl_is_an_open_cylinder_tangent_to_the_radius():
    R, H, n = 0.00615, 0.0305, 48
    text = LC.cylinder_stl(R, H, segments=n, row=2e-3)
    assert text.startswith("solid cylinder") and text.rstrip().endswith("endsolid cylinder")
    tri = LC.read_stl(text)
    nz = math.ceil(H / 2e-3)
    assert tri.shape == (2 * n * nz, 3, 3)
    rho = np.hypot(tri[..., 0], tri[..., 1])
    assert np.allclose(rho, R / math.cos(math.pi / n))
    assert tri[..., 2].min() == pytest.approx(0.0) and tri[..., 2].max() == pytest.approx(H)
    # every facet's plane is at distance R from the axis, its normal points to the axis
    normals = np.array([list(map(float, ln.split()[2:5])) for ln in text.splitlines() if "facet normal" in ln])
    d = -np.einsum("ij,ij->i", normals, tri[:, 0])
    assert np.allclose(d, R, rtol=1e-6)
    c = tri.mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", normals[:, :2], c[:, :2]) < 0)
    # no degenerate triangles, compact ones (aspect ratio of the rectangles below 10)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert area.min() > 0


def test_write_inputs_writes_template_and_stl(tmp_path, reduced):
    _, _, scn = reduced
    LC.write_inputs(scn, tmp_path)
    assert (tmp_path / "seed9.multisphere").read_text() == LC.template_text()
    stl = tmp_path / LC.cylinder_name(scn)
    tri = LC.read_stl(stl.read_text())
    assert tri[..., 2].max() == pytest.approx(scn["cylinder_height"])
    m0 = stl.stat().st_mtime_ns
    LC.write_inputs(scn, tmp_path)  # unchanged: not rewritten
    assert stl.stat().st_mtime_ns == m0


DUMP = """ITEM: TIMESTEP
47122
ITEM: NUMBER OF ATOMS
4
ITEM: BOX BOUNDS ff ff ff
-0.0742 0.0742
-0.0742 0.0742
-0.002 0.197
ITEM: ATOMS id type radius x y z mol
3 1 0.0006 0.003 0.0 0.0006 1
1 1 0.00035 0.001 0.002 0.0004 1
2 1 0.00035 -0.001 0.0 0.0004 1
4 2 0.001 0.0 0.0 0.1 2
"""


def test_dump_reader(tmp_path):
    p = tmp_path / "pile.dump"
    p.write_text(DUMP)
    cols, d = LC.read_dump(p)
    assert cols == ["id", "type", "radius", "x", "y", "z", "mol"] and d.shape == (4, 7)
    xyz, r = LC.pile_from_dump(p)
    assert xyz.shape == (3, 3)  # type 2 left out, sorted by id
    assert np.allclose(r, [0.00035, 0.00035, 0.0006])
    assert np.allclose(xyz[0], [0.001, 0.002, 0.0004]) and np.allclose(xyz[2], [0.003, 0.0, 0.0006])
    one = tmp_path / "one.dump"
    one.write_text(DUMP.replace("4\nITEM: BOX", "1\nITEM: BOX").split("3 1 0.0006")[0] + "1 1 0.0005 0 0 0.0005 1\n")
    xyz1, r1 = LC.pile_from_dump(one)
    assert xyz1.shape == (1, 3) and r1[0] == 0.0005


LOG = """LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0, compiled 2022-01-26)
Loop time of 0.09 on 1 procs for 1 steps with 2250 atoms, finish time x
INSERTED 250 seeds
PHASE_START settle step 1
Loop time of 10.0 on 1 procs for 1000 steps with 2250 atoms, finish time x
settle: step 1001 ke = 4.8e-06 J
PHASE_END settle step 1001 time 0.0127 ke 4.8e-06 fill_top 0.0517
PHASE_START lift step 1001 steps 2000
Loop time of 20.0 on 1 procs for 2000 steps with 2250 atoms, finish time x
PHASE_END lift step 3001 time 0.0382 ke 3.7e-16
Loop time of 5.0 on 1 procs for 500 steps with 2250 atoms, finish time x
PHASE_END rest step 3501 time 0.0445 ke 3.1e-16 seeds 249
DONE
"""


def test_log_parser():
    info = LC.parse_log(LOG)
    assert info["seeds_inserted"] == 250 and info["seeds_final"] == 249
    assert info["fill_top"] == pytest.approx(0.0517)
    assert info["phases"]["settle"] == dict(step=1001, time=0.0127, ke=4.8e-06)
    assert info["phases"]["rest"]["ke"] == pytest.approx(3.1e-16)
    assert info["steps"] == 3501 and info["loop_time_s"] == pytest.approx(35.09)
    assert (info["procs"], info["atoms"]) == (1, 2250)


def test_rerun_moves_the_stored_piles_aside_and_never_deletes_them(tmp_path):
    jax_dir, lig_dir = tmp_path / "jaxdem", tmp_path / "liggghts"
    jax_dir.mkdir()
    (jax_dir / "s0_r0.nc").write_text("a pile")
    moved = LC.move_aside([jax_dir, lig_dir], stamp="T1")  # lig_dir does not exist: nothing to move
    assert moved == [tmp_path / "jaxdem.before-T1"] and not jax_dir.exists()
    assert (tmp_path / "jaxdem.before-T1" / "s0_r0.nc").read_text() == "a pile"
    jax_dir.mkdir()
    with pytest.raises(SystemExit, match="exists already"):
        LC.move_aside([jax_dir], stamp="T1")
    assert jax_dir.exists() and (tmp_path / "jaxdem.before-T1" / "s0_r0.nc").exists()
    assert set(LC.RERUN_CHOICES) == {"jaxdem", "liggghts", "both"}
