"""The LIGGGHTS engine of the lifted cylinder (issue #21): the input it writes, its refusals, its faults, and a
tiny LIGGGHTS campaign end to end.

Most tests need no LIGGGHTS: they check the ``-var`` values and refusals, or run ``demcal simulate --engine
liggghts`` against fake executables (one that exits 1, one that sleeps past the time limit, one that writes
a small dump and the log lines the input prints).  The campaign test runs the real binary on two tiny piles
and is skipped with a visible reason where LIGGGHTS is not installed."""
from __future__ import annotations

import contextlib
import functools
import io
import json
import math
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from jaxdem.scenarios.lifted_cylinder import liggghts as LIG
from jaxdem.scenarios.lifted_cylinder.config import get_preset

REAL = shutil.which("liggghts") or shutil.which("lmp_auto")
needs_liggghts = pytest.mark.skipif(REAL is None, reason="LIGGGHTS not installed: apt-get install -y liggghts")


@pytest.fixture(scope="module", autouse=True)
def cheap_seed():
    """jaxdem's seed built on a coarser volume grid (its default costs ~4 CPU seconds); the engine looks
    it up in jaxdem.physics.shapes through the one in-process cache, so every number below comes from it."""
    import jaxdem.physics.shapes as shapes
    from jaxdem import simulation

    orig = shapes.green_onion_seed
    shapes.green_onion_seed = functools.partial(orig, resolution=60)
    simulation._CACHE.pop(("template", "green_onion_seed"), None)
    yield
    shapes.green_onion_seed = orig
    simulation._CACHE.pop(("template", "green_onion_seed"), None)


def run_main(argv):
    """``demcal`` in this process: (exit code, stdout, stderr)."""
    from inference.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def tiny(**changes):
    return get_preset("tiny", **{"rolling_model": "cdt", **changes})


def one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.startswith("demcal simulate: error:")]
    assert len(lines) == 1, err
    return lines[0]


# ---- the input, no binary ----------------------------------------------------------------------------

def test_variables_are_the_inputs_and_jaxdem_numbers():
    from jaxdem.physics.materials import Material
    from jaxdem.scenarios.lifted_cylinder import DEFAULTS, time_step

    for model, name in LIG.ROLLING.items():
        for limit in (False, True):
            cfg = tiny(rolling_model=model, limit_normal_force=limit)
            dt = time_step(cfg, {})
            scn = LIG.scenario(cfg, dt)
            p = {**DEFAULTS, "friction_pp": 0.5, "youngs_modulus": 2e7}
            v = LIG.liggghts_variables(scn, p, LIG.insertion_seed(3), Path("/tmp/x"), "pile", LIG.size_seed(3))
            assert set(v) == LIG.input_variables()
            assert v["rolling"] == name and v["limitforce"] == ("on" if limit else "off")
    # jaxdem's epsd is not LIGGGHTS' epsd2; LIGGGHTS' default cdt (torsion removed) is jaxdem's cdt_notorsion (#35)
    assert LIG.ROLLING == {"cdt": "cdt", "cdt_notorsion": "cdt", "epsd2": "epsd2", "none": "off"}
    text = LIG.INPUT.read_text()
    assert "rolling_friction ${rolling}" in text and "limitForce ${limitforce}" in text
    assert "thermo_modify lost ignore" in text and "nspheres ${nspheres}" in text
    assert float(v["dt"]) == pytest.approx(dt, rel=1e-9) and int(v["chunk"]) == cfg.chunk_steps
    assert int(v["nsettle"]) == math.ceil(cfg.settle_time / dt) and int(v["nrest"]) == math.ceil(cfg.rest_time / dt)
    assert float(v["E_seed"]) == pytest.approx(2e7 * cfg.stiffness_scale) and float(v["mu_pp"]) == 0.5
    assert float(v["E_steel"]) == float(Material.steel().youngs_modulus)
    from jaxdem.physics.shapes import green_onion_seed

    t = green_onion_seed()
    assert int(v["nspheres"]) == t.n_spheres and int(v["nseeds"]) == cfg.n_seeds
    m = DEFAULTS["density"] * t.volume * np.sum(np.array(scn["size_weights"]) * np.array(scn["size_scales"]) ** 3)
    assert float(v["ke_rest"]) == pytest.approx(0.5 * cfg.n_seeds * m * cfg.rest_speed**2, rel=1e-6)
    # seeds: primes > 10000 that LIGGGHTS accepts (< 2^31), distinct per packing seed
    seeds = [LIG.insertion_seed(s) for s in range(5)] + [LIG.size_seed(s) for s in range(5)]
    assert len(set(seeds)) == 10 and all(10000 < s < 2**31 and LIG._is_prime(s) for s in seeds)
    assert LIG.insertion_seed(10**9) < 2**31


def test_timeout_grows_with_the_preset_cost():
    from jaxdem.scenarios.lifted_cylinder import time_step

    cost = {}
    for name in ("tiny", "reduced"):
        cfg = get_preset(name, rolling_model="cdt")
        scn = LIG.scenario(cfg, time_step(cfg, {}))
        cost[name] = LIG.expected_pile_seconds(scn)
        assert LIG.default_timeout(scn) == max(LIG.MIN_TIMEOUT, LIG.TIMEOUT_FACTOR * cost[name])
    assert cost["reduced"] > cost["tiny"] > 0
    assert LIG.default_timeout(LIG.scenario(get_preset("reduced", rolling_model="cdt"), 1.27e-5)) < 3600  # not hours


def test_refusals_name_the_field(monkeypatch):
    with pytest.raises(ValueError) as e:
        LIG.check_config(get_preset("tiny"))  # edem, the default
    assert "rolling_model=edem" in str(e.value) and "--config rolling_model=cdt" in str(e.value)
    assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match=r"^rolling_model=epsd \(Ai et al.*use --config rolling_model=epsd2"):
        LIG.check_config(tiny(rolling_model="epsd"))  # jaxdem's epsd is not LIGGGHTS' epsd2 (cross-checked)
    with pytest.raises(ValueError, match=r"^rolling_omega_reg=0.001 cannot be expressed"):
        LIG.check_config(tiny(rolling_model="cdt", rolling_omega_reg=0.001))  # LIGGGHTS has no regularisation
    for template in ("cube", "sphere:0.0008"):
        with pytest.raises(ValueError, match=f"^template='{template}' cannot be expressed in the LIGGGHTS input"):
            LIG.check_config(tiny(template=template))
    # a field the input does not express must keep its default
    monkeypatch.setattr(LIG.script, "EXPRESSED", LIG.EXPRESSED - {"generation_height"})  # where check_config reads it
    LIG.check_config(tiny())
    with pytest.raises(ValueError, match=r"^generation_height=0.05 cannot be expressed in the LIGGGHTS input"):
        LIG.check_config(tiny(generation_height=0.05))


def test_cli_refuses_edem_and_missing_liggghts_in_one_line(tmp_path, monkeypatch):
    out = tmp_path / "s.nc"
    rc, _, err = run_main(["simulate", "--engine", "liggghts", "--preset", "tiny", "--out", out])
    assert rc == 2 and "--config rolling_model=cdt" in one_line(err) and not out.exists()
    rc, _, err = run_main(["simulate", "--engine", "liggghts", "--preset", "tiny", "--config", "rolling_model=cdt",
                           "--liggghts", tmp_path / "nothing", "--out", out])
    assert rc == 2 and "LIGGGHTS not found at" in one_line(err) and not out.exists()
    monkeypatch.setenv("PATH", str(tmp_path))  # no liggghts on PATH
    with pytest.raises(LIG.LiggghtsNotFound) as e:
        LIG.find_liggghts()
    assert str(e.value) == "LIGGGHTS not found: install with apt-get install -y liggghts (or pass --liggghts PATH)"
    rc, _, err = run_main(["simulate", "--engine", "liggghts", "--preset", "tiny", "--config", "rolling_model=cdt",
                           "--out", out])
    assert rc == 2 and one_line(err).endswith(str(e.value)) and not out.exists()
    rc, _, err = run_main(["simulate", "--preset", "tiny", "--liggghts-timeout", "5"])
    assert rc == 2 and "needs --engine liggghts" in one_line(err)


def test_help_says_edem_needs_another_rolling_model(capsys):
    from inference.cli import build_parser

    with pytest.raises(SystemExit):
        build_parser().parse_args(["simulate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--engine {jaxdem,liggghts}" in text and "rolling_model=cdt" in text and "edem" in text
    assert "--liggghts PATH" in text and "--liggghts-timeout SECONDS" in text


# ---- faults and the Dataset, with fake executables ---------------------------------------------------

FAKE = '''#!{python}
"""A fake LIGGGHTS: answers the version probe, fails for the friction FAKE_FAIL_MU, else writes the dumps
and log lines of lifted_cylinder.in (a small heap of FAKE_KEEP of the seeds) and counts its runs."""
import os, sys
import numpy as np
a = sys.argv[1:]
if "/dev/null" in a:
    print("LIGGGHTS (Version fake 0.1)")
    sys.exit(0)
v = {{a[i + 1]: a[i + 2] for i in range(len(a)) if a[i] == "-var"}}
with open(os.environ["FAKE_COUNT"], "a") as f:
    f.write(v["mu_pp"] + "\\n")
if v["mu_pp"] == os.environ.get("FAKE_FAIL_MU"):
    print("ERROR: fake crash")
    sys.exit(1)
n, k = int(v["nseeds"]), int(v["nspheres"])
keep = int(os.environ.get("FAKE_KEEP", n))
rng = np.random.default_rng(int(v["seed"]))
def dump(path, bodies):
    rows = []
    for b in range(bodies):
        c = rng.uniform(-2e-3, 2e-3, 3)
        c[2] = 1.5e-3 + 4e-3 * rng.uniform()
        for s in range(k):
            p = c + rng.uniform(-5e-4, 5e-4, 3)
            rows.append(f"{{b * k + s + 1}} 1 0.0004 {{p[0]}} {{p[1]}} {{p[2]}} {{b + 1}}")
    with open(path, "w") as f:
        f.write(f"ITEM: TIMESTEP\\n300\\nITEM: NUMBER OF ATOMS\\n{{len(rows)}}\\nITEM: BOX BOUNDS ff ff ff\\n"
                "-0.04 0.04\\n-0.04 0.04\\n-0.002 0.2\\nITEM: ATOMS id type radius x y z mol\\n")
        f.write("\\n".join(rows) + "\\n")
print(f"INSERTED {{n}} seeds")
print("PHASE_END settle step 100 time 0.002 ke 1e-06 fill_top 0.006")
dump(os.path.join(v["outdir"], v["stem"] + ".fill.dump.tmp"), n)
print("PHASE_END lift step 200 time 0.004 ke 1e-09")
print(f"PHASE_END rest step 300 time 0.006 ke 1e-15 seeds {{keep}}")
print("Loop time of 0.01 on 1 procs for 300 steps with 216 atoms, finish time x")
dump(os.path.join(v["outdir"], v["stem"] + ".dump.tmp"), keep)
print("DONE")
'''


def fake(tmp_path, name="fake_liggghts", body=None) -> Path:
    p = tmp_path / name
    p.write_text(body if body is not None else FAKE.format(python=sys.executable))
    p.chmod(0o755)
    return p


def design(tmp_path, mus=(0.4, 0.5)) -> Path:
    d = tmp_path / "design.csv"
    d.write_text("friction_pp\n" + "\n".join(f"{m}" for m in mus) + "\n")
    return d


def base_args(exe, store, d, *more):
    return ["simulate", "--engine", "liggghts", "--preset", "tiny", "--config", "rolling_model=cdt", "--design", d,
            "--out", store, "--liggghts", exe, "--quiet", "--json", "--no-image", *more]


def test_a_dying_pile_is_reported_and_a_rerun_runs_exactly_the_missing_piles(tmp_path, monkeypatch):
    count = tmp_path / "count"
    monkeypatch.setenv("FAKE_COUNT", str(count))
    monkeypatch.setenv("FAKE_FAIL_MU", "0.5")
    monkeypatch.setenv("FAKE_KEEP", "23")  # 1 of 24 seeds lost: more than 1 %
    exe, store, d = fake(tmp_path), tmp_path / "runs.nc", design(tmp_path)
    rc, out, err = run_main(base_args(exe, store, d))  # both runs in one batch: the batch is not stored
    line = one_line(err)
    assert rc == 2 and "run 1 replicate 0: exit 1, no dump (ERROR: fake crash" in line and "rerun the same" in line
    assert "LIGGGHTS pile run 1 replicate 0 failed, not stored" in err  # reported when it ended
    assert not store.exists() and sorted(count.read_text().split()) == ["0.4", "0.5"]
    # #34: it said "0 other batch(es) finished and are stored in runs.nc", which did not exist
    assert f"no batch finished: nothing is stored in {store} (it was not written)" in line
    assert f"the finished piles are kept in {store}.piles/" in line
    monkeypatch.delenv("FAKE_FAIL_MU")
    rc, out, err = run_main(base_args(exe, store, d))
    assert rc == 0, err
    assert count.read_text().split()[2:] == ["0.5"]  # run 0's pile was kept: only run 1 ran again
    res = json.loads(out)
    assert res["engine"] == "liggghts" and res["runs"] == 2 and res["batches_done"] == 1
    assert "lost_many_seeds" in err and "run 0 replicate 0 (1 seeds)" in err
    ds = xr.open_dataset(store)
    from jaxdem.measure.pile import PILE_ANGLE_NAMES

    for name in [*PILE_ANGLE_NAMES, "seeds_on_plate", "at_rest", "simulated_time", "wall_seconds", "packing_seed",
                 "final_sphere_position", "sphere_radius", "fill_height", "fill_level", "final_kinetic_energy"]:
        assert name in ds, name
    assert ds["repose_angle"].dims == ("run", "replicate") and ds["simulated_time"].dims == ("run",)
    assert ds["seeds_lost"].values.ravel().tolist() == [1, 1] and ds["lost_many_seeds"].values.all()
    assert (ds["seeds_on_plate"].values <= 23).all() and ds["at_rest"].values.all()
    D = get_preset("tiny").cylinder_diameter  # bulk density as jaxdem defines it: seed mass over the levelled fill
    assert np.allclose(ds["bulk_density"], ds["seed_mass"] / (np.pi * D**2 / 4 * ds["fill_level"]))
    assert (ds["cpu_seconds"].values > 0).all() and ds["cpu_seconds"].dims == ("run",)
    # #34: run 0's pile was reused from the piles folder: it counts at what it cost, not 0 (nor a share of the
    # batch's processes)
    assert np.isfinite(ds["pile_cpu_seconds"].values).all() and (ds["pile_cpu_seconds"].values > 0).all()
    np.testing.assert_allclose(ds["cpu_seconds"], ds["pile_cpu_seconds"].sum("replicate"))
    side = json.loads(next((Path(f"{store}.piles")).glob("*/pile.json")).read_text())
    assert side["cpu_s"] > 0
    assert ds.attrs["engine"] == "liggghts" and ds.attrs["liggghts_version"] == "fake 0.1"
    assert ds.attrs["liggghts_input"] == LIG.INPUT.read_text()
    assert set(json.loads(ds.attrs["liggghts_variables"])) == LIG.input_variables()
    assert json.loads(ds.attrs["campaign_config"])["engine"] == "liggghts"
    # lost seeds' spheres are stored below the plate (finite, never measured)
    assert np.isfinite(ds["final_sphere_position"].values).all() and (ds["final_sphere_position"][..., 2] == -1).any()
    ds.close()
    n = len(count.read_text().split())
    rc, out2, _ = run_main(base_args(exe, store, d))  # all stored: nothing runs
    assert rc == 0 and len(count.read_text().split()) == n and json.loads(out2)["repose_angle"] == res["repose_angle"]
    rc, _, err = run_main(["simulate", "--preset", "tiny", "--config", "rolling_model=cdt", "--design", d, "--out",
                           store, "--quiet"])  # jaxdem may not resume a LIGGGHTS store
    assert rc == 2 and "engine=liggghts" in one_line(err) and "engine unset (the default, jaxdem)" in one_line(err)


def test_one_runs_schema_for_both_engines(tmp_path, monkeypatch, capsys):
    """#34: the two engines' stores did not look alike (no engine attr in jaxdem's, wall_seconds a sum of pile
    times in one and a batch share in the other, seeds_on_plate without units and five variables without long
    names in LIGGGHTS'); both now pass one schema check, and the text summary names the engine."""
    from jaxdem.scenarios.lifted_cylinder.dataset import runs_schema, schema_problems

    monkeypatch.setenv("FAKE_COUNT", str(tmp_path / "count"))
    monkeypatch.setenv("JAXDEM_FORCE_KERNEL", "auto")
    d = design(tmp_path)
    stores = {"jaxdem": tmp_path / "jd.nc", "liggghts": tmp_path / "lig.nc"}
    rc, out, err = run_main(["simulate", "--preset", "tiny", "--config", "rolling_model=cdt", "--design", d, "--out",
                             stores["jaxdem"], "--quiet", "--no-image"])
    assert rc == 0, err
    assert "engine jaxdem (force kernel" in out.splitlines()[0]
    rc, out, err = run_main([a for a in base_args(fake(tmp_path), stores["liggghts"], d) if a != "--json"])
    assert rc == 0, err
    assert out.splitlines()[0].startswith("preset tiny, engine liggghts: 2 run(s) x 1 replicate(s)")
    shapes = {}
    for engine, path in stores.items():
        with xr.open_dataset(path) as ds:
            assert schema_problems(ds) == [], engine
            assert ds.attrs["engine"] == engine
            # wall_seconds is each run's share of its batch's wall time in both
            assert float(ds["wall_seconds"].sum()) == pytest.approx(ds.attrs["batch_wall_seconds"], rel=1e-9)
            shapes[engine] = {k: (ds[k].dims, ds[k].attrs.get("units")) for k in runs_schema()}
    assert shapes["jaxdem"] == shapes["liggghts"]


def test_the_reason_of_a_failed_pile_is_its_own():
    """#34: a pile killed from outside (kill -9) quoted the log's last line, an unrelated LIGGGHTS warning, as
    its reason; now a signal is named as such, an ERROR line is the reason, any other last line is labelled."""
    log = "LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0)\nWARNING: Using 'neigh_modify every 1 delay 0 check yes' setting\n"
    why = LIG.failure_reason(-9, log, False, "; log /x/pile.log")
    assert why == "killed by SIGKILL (signal 9: from outside LIGGGHTS, not its time limit), no dump; log /x/pile.log"
    assert "WARNING" not in why
    err = log + "ERROR: Lost atoms: original 216 current 215 (../thermo.cpp:398)\n" + "WARNING: after the error\n"
    assert LIG.failure_reason(1, err, False) == "exit 1, no dump (ERROR: Lost atoms: original 216 current 215 " \
                                                "(../thermo.cpp:398))"
    assert LIG.failure_reason(0, log, True) == ("exit 0, the log ends without DONE (its last line: WARNING: Using "
                                                "'neigh_modify every 1 delay 0 check yes' setting)")
    # a warning that mentions an error is no error line
    assert LIG._log_errors("WARNING: ERROR-prone setting\nERROR on proc 0: bad\n") == ["ERROR on proc 0: bad"]


def test_a_pile_past_the_time_limit_is_killed(tmp_path):
    pids = tmp_path / "pids"
    exe = fake(tmp_path, "sleepy", f'#!/bin/sh\ncase "$*" in *"/dev/null"*) exit 0;; esac\necho $$ >> {pids}\n'
                                   "exec sleep 60\n")
    store, d = tmp_path / "runs.nc", design(tmp_path)
    t0 = time.perf_counter()
    rc, _, err = run_main(base_args(exe, store, d, "--liggghts-timeout", "2"))
    line = one_line(err)
    assert rc == 2 and time.perf_counter() - t0 < 30 and not store.exists()
    assert "run 0 replicate 0: killed after 2 s, the time limit" in line and "run 1 replicate 0" in line
    for pid in map(int, pids.read_text().split()):
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_a_pile_that_loses_its_spheres_is_killed_at_once(tmp_path, monkeypatch):
    """blind_B, run 36: a pile lost 17433 of its 18000 spheres in the settle and then stalled for 20 min; the log
    is read while the pile runs, so such a blow-up is killed and named, not left to the time limit."""
    from jaxdem.scenarios.lifted_cylinder.liggghts import watch

    assert watch.lost_spheres("Loop time of 1 on 1 procs for 1000 steps with 18000 atoms\n") is None
    assert watch.lost_spheres("with 18000 atoms\nwith 17950 atoms\n") is None  # a few seeds out of the box
    assert watch.lost_spheres("with 18000 atoms\nwith 702 atoms\nwith 567 atoms\n") == \
        "lost 17433 of its 18000 spheres (a blow-up: they left the domain)"
    monkeypatch.setattr(watch, "LOG_CHECK_S", 0.2)
    exe = fake(tmp_path, "blowup", '#!/bin/sh\ncase "$*" in *"/dev/null"*) exit 0;; esac\n'
                                   'echo "Loop time of 1 on 1 procs for 1000 steps with 18000 atoms"\n'
                                   'echo "Loop time of 9 on 1 procs for 1000 steps with 567 atoms"\nexec sleep 60\n')
    store, d = tmp_path / "runs.nc", design(tmp_path)
    t0 = time.perf_counter()
    rc, _, err = run_main(base_args(exe, store, d, "--liggghts-timeout", "50"))
    assert rc == 2 and time.perf_counter() - t0 < 30 and not store.exists()
    assert "lost 17433 of its 18000 spheres" in one_line(err)


CHUNKS_IN = """atom_style granular
atom_modify map array sort 0 0
boundary f f f
units si
region box block 0 1 0 1 0 1 units box
create_box 1 box
thermo 100
timestep 1e-5
variable i loop 8
label chunk
run 100
shell sleep 1
next i
jump SELF chunk
"""


@needs_liggghts
def test_a_running_pile_s_log_is_readable_as_it_runs(tmp_path):
    """blind_B, runs 42 and 47: LIGGGHTS's stdout into a file is block-buffered, so the watch read an empty log while
    the piles lost their spheres.  A real LIGGGHTS in 100-step chunks, 1 s apart, started as a pile is: its first
    ``Loop time ... with N atoms`` line is in the log while the process still runs."""
    from jaxdem.scenarios.lifted_cylinder.liggghts.watch import start_logged

    inp = tmp_path / "chunks.in"
    inp.write_text(CHUNKS_IN)
    proc, log = start_logged(LIG.liggghts_command(REAL, {}, input_file=inp), tmp_path / "pile.log", tmp_path)
    try:
        seen, t0 = False, time.perf_counter()
        while not seen and proc.poll() is None and time.perf_counter() - t0 < 6:
            time.sleep(0.2)
            seen = "with 0 atoms" in (tmp_path / "pile.log").read_text(errors="replace")
        running = proc.poll() is None
    finally:
        proc.kill()
        proc.wait()
        log.close()
    assert seen and running


def test_the_lift_stops_where_the_box_ends():
    """blind_B, runs 42 and 47: a seed thrown high in the settle set the fill top, and the lift carried the cylinder
    mesh out of the box (LIGGGHTS: "Mesh elements have been lost / left the domain").  The lift is clamped at the
    insertion top + 2 bounding radii, and the box holds the cylinder lifted that far."""
    from jaxdem.scenarios.lifted_cylinder import DEFAULTS

    scn = LIG.scenario(get_preset("medium", rolling_model="cdt"), 1e-5)
    v = LIG.liggghts_variables(scn, dict(DEFAULTS), LIG.insertion_seed(0), Path("."), "pile")
    text = LIG.INPUT.read_text()
    assert "(${fillnow}>${fillmax})*${fillmax}" in text and "LIFT_CLAMPED" in text
    fillmax = float(v["fillmax"])
    assert fillmax == pytest.approx(scn["insert_height"] + 2 * scn["bounding_radius"])
    mesh_top_lifted = scn["cylinder_height"] + fillmax + scn["clearance"]
    assert mesh_top_lifted < scn["box"]["zhi"]


# ---- a tiny LIGGGHTS campaign -----------------------------------------------------------------------

@needs_liggghts
def test_tiny_liggghts_campaign_runs_resumes_and_survives_a_dead_pile(tmp_path, monkeypatch):
    """Two tiny piles (friction_pp 0.4, 0.5), one batch each: the second pile's process dies (a wrapper
    exits 1 for it), the first is stored; a rerun runs only the second; a third call runs nothing."""
    calls, fail = tmp_path / "calls", tmp_path / "fail"
    wrapper = fake(tmp_path, "wrapper", f'#!/bin/sh\ncase "$*" in *"/dev/null"*) exec {REAL} "$@";; esac\n'
                                        f'echo run >> {calls}\n'
                                        f'case "$*" in *"-var mu_pp 0.5 "*) [ -e {fail} ] && exit 1;; esac\n'
                                        f'exec {REAL} "$@"\n')
    fail.write_text("")
    store, d = tmp_path / "runs.nc", design(tmp_path)
    args = base_args(wrapper, store, d, "--batch-size", "1")
    t0 = time.perf_counter()
    rc, _, err = run_main(args)
    first = time.perf_counter() - t0
    line = one_line(err)
    assert rc == 2 and "run 1 replicate 0: exit 1" in line and "1 other batch(es) finished" in line
    with xr.open_dataset(store) as ds:
        assert ds["run"].values.tolist() == [0] and ds.attrs["engine"] == "liggghts"
        assert int(ds["seeds_on_plate"].sum()) + int(ds["seeds_lost"].sum()) <= 24
    fail.unlink()
    t0 = time.perf_counter()
    rc, out, err = run_main(args)
    second = time.perf_counter() - t0
    assert rc == 0, err
    assert calls.read_text().split() == ["run"] * 3  # run 0, run 1 (died), run 1 again
    res = json.loads(out)
    assert res["runs"] == 2 and res["engine"] == "liggghts" and res["batches_done"] == 1
    assert all(math.isfinite(a) for a in res["repose_angle"] if a is not None)
    rc, out2, _ = run_main(args)
    assert rc == 0 and calls.read_text().split() == ["run"] * 3
    assert json.loads(out2)["repose_angle"] == res["repose_angle"]
    with xr.open_dataset(store) as ds:
        assert ds.attrs["liggghts_version"].startswith("LIGGGHTS-PUBLIC 3.8")
        assert (ds["pile_steps"].values > 0).all() and (ds["pile_wall_seconds"].values > 0).all()
        assert ds["run"].values.tolist() == [0, 1] and ds["final_sphere_position"].shape[2] == 24 * 9
        assert (ds["bulk_density"].values > 0).all() and (ds["seed_mass"].values > 0).all()
        from jaxdem.scenarios.lifted_cylinder.dataset import schema_problems

        assert schema_problems(ds) == []  # the one runs schema of both engines (#34)
        assert (ds["pile_cpu_seconds"].values > 0.5).all()  # a real tiny pile costs seconds of CPU
    print(f"tiny LIGGGHTS piles: first call {first:.1f} s (1 pile ran), second {second:.1f} s (1 pile ran)")


def test_the_liggghts_twin_is_a_package_of_parts_with_the_old_names():
    """#34: liggghts.py (971 lines: input script, runner, dump reader and store) is a package whose files say those
    parts; every name other code imports from the one module is still there, and the input file is found."""
    import importlib

    parts = {"script": ["INPUT", "ROLLING", "check_config", "scenario", "liggghts_variables", "liggghts_command",
                        "cylinder_stl", "with_insert_height", "insertion_seed", "size_classes", "template_text"],
             "runner": ["find_liggghts", "liggghts_version", "LiggghtsNotFound", "PileFailed", "Pile", "run_pile",
                        "failure_reason"],
             "dumps": ["parse_log", "read_dump", "pile_from_dump", "measure_pile"],
             "store": ["liggghts_dataset"], "batch": ["simulate_repose_liggghts", "simulate"]}
    for part, names in parts.items():
        mod = importlib.import_module(f"jaxdem.scenarios.lifted_cylinder.liggghts.{part}")
        assert len(Path(mod.__file__).read_text().splitlines()) < 400, part
        for name in names:
            assert getattr(LIG, name) is getattr(mod, name), name
    assert set(LIG.__all__) <= set(dir(LIG)) and LIG.INPUT.is_file()
    from jaxdem.campaigns.engines import LIGGGHTS_TWINS

    assert importlib.import_module(LIGGGHTS_TWINS["lifted_cylinder"]).simulate is LIG.simulate_repose_liggghts
