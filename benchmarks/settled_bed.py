"""Benchmark: a settled bed in jaxdem against the same bed in LIGGGHTS 3.8 (sphere-steps per second).

The bed: 14,400 spheres of 1.2 mm (or 1,600 nine-sphere green-onion seeds = 14,400 spheres) at rest
in a 36 mm steel cylinder on a steel plate; Hertz + Mindlin tangential history + rolling friction
(LIGGGHTS ``cdt``; jaxdem ``rolling_model='cdt'``, or 'edem' with ``--rolling edem``), seed-like
materials (MATERIALS below, the same numbers as benchmarks/liggghts/materials.in), dt = 4e-6 s.

Bed source: LIGGGHTS settles the bed (benchmarks/liggghts/settled_bed.in, clump_bed.in) and dumps
the final positions; jaxdem starts from THOSE positions (spheres: centres; seeds: centre of mass
and orientation fitted to the nine dumped sphere centres, Kabsch), with zero velocities. When
LIGGGHTS is absent, the positions committed in benchmarks/liggghts/beds.npz (the same LIGGGHTS
bed) are used. Both codes time the same number of steps on that bed after a warm-up.

Timing: medians. LIGGGHTS: one run of ``--steps`` after ``--warmup`` steps, split into
``--blocks`` blocks by its ``thermo`` cpu column (wall seconds); the rate is the median over
blocks (the total "Loop time" is printed too). jaxdem: the same steps in ``--blocks`` jitted
``lax.scan`` chunks after one compiled warm-up chunk; median over chunks. On a shared machine
the numbers are noisy: the medians and the spread (min-max) are printed.

Usage:
    python benchmarks/settled_bed.py                 # full benchmark (20,000 steps each; long)
    python benchmarks/settled_bed.py --steps 2000    # shorter
    python benchmarks/settled_bed.py --json          # last line: one JSON object
    python benchmarks/settled_bed.py --no-liggghts   # jaxdem only
"""
from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
LIGGGHTS_DIR = HERE / "liggghts"
OUT = HERE / "out"
BEDS_NPZ = LIGGGHTS_DIR / "beds.npz"

# SI units; the same numbers as benchmarks/liggghts/materials.in (seed = type 1, steel = type 2)
MATERIALS = dict(density=1085.0, youngs_modulus=29.8e6, poisson_ratio=0.481,
                 restitution_pp=0.15, friction_pp=0.424, rolling_friction_pp=0.085,
                 restitution_pw=0.39, friction_pw=0.31, rolling_friction_pw=0.085)
STEEL = dict(density=7850.0, youngs_modulus=2.1e11, poisson_ratio=0.30)
DT = 4e-6            # s
SKIN = 0.3e-3        # m, the same as LIGGGHTS `neighbor 0.0003 bin`
JAXDEM_SKIN = [SKIN]  # jaxdem's skin (``--skin`` changes it for experiments; LIGGGHTS keeps 0.3 mm)
CYL_RADIUS = 0.018   # m (36 mm diameter)
CYL_HEIGHT = 0.050   # m (finite cylinder shell in jaxdem; well above the bed)
SPHERE_RADIUS = 0.6e-3
KINDS = ("spheres", "clumps")
# jaxdem variants: float32 (batch 1, the headline), float64, batch (--batch copies, float32),
# float32-tight (float32 with the pair capacity set to 1.15 x the listed pairs), float32-dense (float32
# with the contact kernel over every Verlet slot, contact_skin=0: jaxdem before the near-contact list)
VARIANTS = ("float32", "float64", "batch", "float32-tight", "float32-dense")
JAXDEM_NEAR = {}      # extra Simulation.create keywords (--contact-block)
SCRIPTS = {"spheres": ("settled_bed.in", "settled_bed_run.in", "settled_bed"),
           "clumps": ("clump_bed.in", "clump_bed_run.in", "clump_bed")}


def log(msg=""):
    print(msg, flush=True)


# ---- LIGGGHTS ----------------------------------------------------------------------------------

def find_liggghts():
    """Path of the LIGGGHTS executable (``liggghts`` or ``lmp_*``), or None."""
    for name in ("liggghts", "lmp_auto", "lmp_serial", "lmp_mpi", "lmp"):
        p = shutil.which(name)
        if p:
            return p
    return None


def liggghts_version(exe):
    try:
        out = subprocess.run([exe, "-h"], capture_output=True, text=True, timeout=30).stdout
    except Exception:  # noqa: BLE001
        return "unknown"
    m = re.search(r"LIGGGHTS[^\n]*?(\d+\.\d+\.\d+)", out)
    return m.group(0) if m else "unknown"


def seed_template_text() -> str:
    """jaxdem's nine-sphere seed (jaxdem.physics.shapes.green_onion_seed) as a LIGGGHTS template file (mm)."""
    from jaxdem.physics.shapes import green_onion_seed

    t = green_onion_seed()
    lines = ["# jaxdem.physics.shapes.green_onion_seed(): x y z r (mm), principal body frame, COM at origin"]
    lines += [f"{o[0]:.9f} {o[1]:.9f} {o[2]:.9f} {r:.9f}" for o, r in zip(t.offsets * 1e3, t.radii * 1e3)]
    return "\n".join(lines) + "\n"


def read_template(path: Path):
    """(offsets (k, 3) m, radii (k,) m) of a LIGGGHTS multisphere template file in mm."""
    a = np.loadtxt(path, comments="#").reshape(-1, 4) * 1e-3
    return a[:, :3], a[:, 3]


def run_liggghts(exe, script, ranks=1, variables=None, log_path=None, timeout=3600):
    """Run a LIGGGHTS input script (from the repository root); returns its stdout."""
    from jaxdem.scenarios.lifted_cylinder.liggghts import liggghts_command

    cmd = liggghts_command(exe, {"outdir": OUT, "here": LIGGGHTS_DIR, **(variables or {})}, ranks,
                           input_file=LIGGGHTS_DIR / script)
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=timeout)
    if log_path is not None:
        Path(log_path).write_text(res.stdout + res.stderr)
    if res.returncode != 0 or "ERROR" in res.stdout:
        err = [ln for ln in (res.stdout + res.stderr).splitlines() if "ERROR" in ln]
        raise RuntimeError(f"LIGGGHTS {script} (np={ranks}) failed: {err[-1] if err else res.returncode}")
    return res.stdout


def settle_liggghts(exe, kind, force=False):
    """Settle the bed in LIGGGHTS unless its restart file exists already; returns the dump path."""
    settle, _, stem = SCRIPTS[kind]
    restart, dump = OUT / f"{stem}.restart", OUT / f"{stem}.dump"
    template = OUT / "seed9.multisphere"
    stale = False
    if kind == "clumps":
        stale = not template.exists() or template.read_text() != seed_template_text()
        if stale and restart.exists():
            log("[liggghts] jaxdem's seed template differs from the one the clump bed was settled with: re-settling")
    if restart.exists() and dump.exists() and not force and not stale:
        return dump
    OUT.mkdir(parents=True, exist_ok=True)
    variables = {}
    if kind == "clumps":
        template.write_text(seed_template_text())
        variables["template"] = template
    log(f"[liggghts] settling the {kind} bed ({settle}); this takes a few minutes ...")
    t0 = time.perf_counter()
    out = run_liggghts(exe, settle, 1, variables, OUT / f"settle_{kind}.log")
    m = re.search(r"SETTLED ke = (\S+) J after step (\d+)", out)
    log(f"[liggghts] settled in {time.perf_counter() - t0:.0f} s: "
        + (f"ke = {m.group(1)} J after {m.group(2)} steps" if m else "no SETTLED line (see log)"))
    return dump


_LOOP = re.compile(r"Loop time of (\S+) on (\d+) procs for (\d+) steps with (\d+) atoms")


def parse_timed_run(out: str) -> dict:
    """Block rates from the thermo `cpu` column of the timed run, and its total Loop time."""
    a = out.index("TIMED_RUN_START")
    b = out.index("TIMED_RUN_END")
    seg = out[a:b]
    loops = _LOOP.findall(seg)
    loop_time, procs, steps, atoms = float(loops[-1][0]), int(loops[-1][1]), int(loops[-1][2]), int(loops[-1][3])
    rows = []
    for line in seg.splitlines():
        f = line.split()
        if len(f) >= 4 and f[0].isdigit() and f[1].isdigit():
            try:
                rows.append((int(f[0]), float(f[-1])))
            except ValueError:
                pass
    rates = []
    blocks = [(s1 - s0, c1 - c0) for (s0, c0), (s1, c1) in zip(rows, rows[1:]) if s1 > s0 and c1 > c0]
    longest = max((n for n, _ in blocks), default=0)
    for n, dt in blocks:
        if n >= 0.5 * longest:  # skip the short remainder blocks at the ends
            rates.append(atoms * n / dt)
    m = re.search(r"CONTACTS_PER_SPHERE (\S+)", out)
    return dict(loop_time_s=loop_time, procs=procs, steps=steps, spheres=atoms,
                total_sphere_steps_per_s=atoms * steps / loop_time, block_sphere_steps_per_s=rates,
                sphere_steps_per_s=statistics.median(rates) if rates else atoms * steps / loop_time,
                contacts_per_sphere=float(m.group(1)) if m else None)


def time_liggghts(exe, kind, ranks, steps, warmup, blocks):
    _, run, _ = SCRIPTS[kind]
    every = max(1, steps // blocks)
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = run_liggghts(exe, run, ranks, dict(nsteps=steps, nwarm=warmup, thermo_every=every),
                       OUT / f"liggghts_{kind}_np{ranks}.log")
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = parse_timed_run(out)
    cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
    # CPU seconds of all ranks for setup + warm-up + timed steps: a load-independent figure
    r["cpu_s"] = cpu
    r["sphere_steps_per_cpu_s"] = r["spheres"] * (steps + warmup) / cpu if cpu > 0 else None
    return r


# ---- the bed -----------------------------------------------------------------------------------

def read_dump(path: Path):
    """(columns, data (n, k)) of the last snapshot of a LIGGGHTS custom dump."""
    from jaxdem.measure.pilefiles import read_dump_table

    return read_dump_table(path)


def kabsch(body_pts, world_pts):
    """Rotation R (3, 3) and translation t minimising |R body + t - world| (rows are points)."""
    cb, cw = body_pts.mean(0), world_pts.mean(0)
    h = (body_pts - cb).T @ (world_pts - cw)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    R = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return R, cw - R @ cb


def matrix_to_quat(R):
    """Unit quaternion (w, x, y, z) of a rotation matrix (body to world)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def bed_from_dump(kind, dump: Path) -> dict:
    """Body positions (N, 3) m and quaternions (N, 4) (clumps) from the LIGGGHTS dump."""
    cols, d = read_dump(dump)
    c = {name: i for i, name in enumerate(cols)}
    xyz = d[:, [c["x"], c["y"], c["z"]]]
    if kind == "spheres":
        order = np.argsort(d[:, c["id"]])
        return dict(pos=xyz[order])
    from jaxdem.physics.shapes import ClumpTemplate

    # the template the bed was settled with (written from jaxdem.physics.shapes by settle_liggghts)
    offsets, radii = read_template(dump.parent / "seed9.multisphere")
    t = ClumpTemplate.from_spheres(offsets, radii, name="liggghts_bed_template")
    mol = d[:, c["mol"]].astype(int)
    ids = d[:, c["id"]].astype(int)
    pos, quat, resid = [], [], []
    for m in np.unique(mol):
        sel = np.where(mol == m)[0]
        sel = sel[np.argsort(ids[sel])]
        w = xyz[sel]
        if len(sel) != t.n_spheres:
            raise ValueError(f"clump {m} has {len(sel)} spheres in the dump, expected {t.n_spheres}")
        # LIGGGHTS keeps the template's sphere order within a body (ids in insertion order)
        R, tr = kabsch(t.offsets, w)
        err = np.abs(t.offsets @ R.T + tr - w).max()
        if err > 1e-7:
            raise ValueError(f"clump {m}: template does not fit the dumped spheres (max error {err:.3g} m)")
        pos.append(tr)
        quat.append(matrix_to_quat(R))
        resid.append(err)
    return dict(pos=np.array(pos), quat=np.array(quat), fit_error_m=float(np.max(resid)),
                template_offsets=offsets, template_radii=radii)


def load_bed(kind, exe) -> dict:
    """The settled bed for ``kind``: the LIGGGHTS dump in benchmarks/out (settled first if LIGGGHTS
    is here and the dump is missing), else the committed beds.npz."""
    _, _, stem = SCRIPTS[kind]
    dump = OUT / f"{stem}.dump"
    if exe is not None or dump.exists():
        if exe is not None:
            dump = settle_liggghts(exe, kind)
        bed = bed_from_dump(kind, dump)
        bed["source"] = f"LIGGGHTS dump {dump.relative_to(ROOT)}"
        if kind == "clumps" and (OUT / "seed9.multisphere").read_text() != seed_template_text():
            log("NOTE: this clump bed was settled with an older seed template than jaxdem.physics.shapes has now "
                "(both codes still run the same, older seed); rerun with LIGGGHTS installed to re-settle")
        return bed
    if not BEDS_NPZ.exists():
        raise RuntimeError(f"LIGGGHTS is not installed and {BEDS_NPZ} is missing: no settled bed to time")
    z = np.load(BEDS_NPZ)
    bed = {"pos": z[f"{kind}_pos"].astype(float)}
    for key in ("quat", "template_offsets", "template_radii"):
        if f"{kind}_{key}" in z:
            bed[key] = z[f"{kind}_{key}"].astype(float)
    bed["source"] = f"{BEDS_NPZ.relative_to(ROOT)} (a LIGGGHTS bed committed with the benchmark)"
    return bed


def save_beds_npz(beds: dict):
    """Store the settled beds (positions, quaternions, seed template) for runs without LIGGGHTS."""
    arrs = {}
    for kind, bed in beds.items():
        for key in ("pos", "quat", "template_offsets", "template_radii"):
            if key in bed:
                # float32 positions: ~1e-9 m resolution, well below the ~0.6 um contact overlaps
                arrs[f"{kind}_{key}"] = bed[key].astype(np.float32 if key in ("pos", "quat") else np.float64)
    np.savez_compressed(BEDS_NPZ, **arrs)


# ---- jaxdem ------------------------------------------------------------------------------------

def make_system(kind, bed, dtype, batch, rolling, pair_capacity=None, dense=False):
    """(sim, params, state) for the bed; ``batch`` identical copies."""
    from jaxdem.physics.materials import Material
    from jaxdem.physics.shapes import sphere
    from jaxdem.simulation import Params, Simulation
    from jaxdem.physics.state import Bodies
    from jaxdem.physics.walls import make_walls

    n = bed["pos"].shape[0]
    if kind == "spheres":
        template = sphere(SPHERE_RADIUS)
    else:
        # the seed the LIGGGHTS bed was settled with (equal to jaxdem.physics.shapes.green_onion_seed()
        # whenever the bed is fresh: settle_liggghts re-settles when the template changes)
        from jaxdem.physics.shapes import ClumpTemplate

        template = ClumpTemplate.from_spheres(bed["template_offsets"], bed["template_radii"], name="seed")
    bodies = Bodies.from_templates(template, n=n)
    walls = make_walls(planes=[dict(point=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0))],
                       cylinders=[dict(center=(0.0, 0.0, 0.0), radius=CYL_RADIUS, height=CYL_HEIGHT)])
    params = Params.create(**MATERIALS, walls=walls, wall_material=Material(**STEEL))
    top = max(float(bed["pos"][:, 2].max()) + 3e-3, 0.03)
    domain = ((-CYL_RADIUS - 1e-3, -CYL_RADIUS - 1e-3, -1e-3), (CYL_RADIUS + 1e-3, CYL_RADIUS + 1e-3, top))
    kw = {} if pair_capacity is None else dict(pair_capacity=int(pair_capacity))
    kw.update(dict(contact_skin=0.0) if dense else JAXDEM_NEAR)
    sim = Simulation.create(bodies, dt=DT, domain=domain, skin=JAXDEM_SKIN[0], rolling_model=rolling, dtype=dtype,
                            **kw)
    pos = np.broadcast_to(bed["pos"], (batch,) + bed["pos"].shape)
    quat = None if "quat" not in bed else np.broadcast_to(bed["quat"], (batch,) + bed["quat"].shape)
    if quat is not None:
        state = sim.init_state(params, pos, quaternions=quat[0], batch=batch)
    else:
        state = sim.init_state(params, pos, batch=batch)
    return sim, params, state


def _block(x):
    import jax

    return jax.block_until_ready(x)


def time_jaxdem(kind, bed, dtype, batch, steps, blocks, rolling, pair_capacity=None, tight=False, dense=False):
    """Median sphere-steps/s over ``blocks`` timed chunks (after a compiled warm-up chunk)."""
    sim, params, state = make_system(kind, bed, dtype, batch, rolling, pair_capacity, dense)
    if tight:  # capacity = 1.15 x the listed pairs of the bed instead of jaxdem's default estimate
        need = int(np.asarray(state.nbr.n_pairs).max())
        sim, params, state = make_system(kind, bed, dtype, batch, rolling, int(1.15 * need) + 64, dense)
    S = sim.bodies_np.n_spheres
    chunk = max(1, steps // blocks)
    t0 = time.perf_counter()
    state = _block(sim.run(state, params, chunk, chunk=chunk))  # compile + warm-up
    t_compile = time.perf_counter() - t0
    builds0 = int(np.asarray(state.nbr.n_builds)[0])
    times = []
    p0 = time.process_time()
    for _ in range(blocks):
        t0 = time.perf_counter()
        state = _block(sim.run(state, params, chunk, chunk=chunk))
        times.append(time.perf_counter() - t0)
    cpu = time.process_time() - p0
    rates = [batch * S * chunk / t for t in times]
    n_pairs = int(np.asarray(state.nbr.n_pairs).max())
    n_near = int(np.asarray(state.nbr.n_c).max()) if sim.config.contact_skin > 0 else None
    return dict(near_contacts=n_near, contact_skin=sim.config.contact_skin,
                sphere_steps_per_s=statistics.median(rates), block_sphere_steps_per_s=rates,
                total_sphere_steps_per_s=batch * S * chunk * blocks / sum(times), warmup_s=t_compile,
                cpu_s=cpu, sphere_steps_per_cpu_s=batch * S * chunk * blocks / cpu if cpu > 0 else None,
                steps=chunk * blocks, batch=batch, dtype=dtype, spheres=S, n_pairs=n_pairs,
                pair_capacity=sim.config.pair_capacity, rebuilds=int(np.asarray(state.nbr.n_builds)[0]) - builds0,
                kinetic_energy_J=float(np.asarray(sim.kinetic_energy(state, params))[0]),
                max_z_m=float(np.asarray(state.pos)[0, :, 2].max()))


_CPU_TIMES: dict = {}


def _median_time(fn, args, repeats, key=None):
    """Median wall time (s) of ``repeats`` calls after a compiling call; the median CPU time of the
    process over the same calls is kept in _CPU_TIMES[key] (less sensitive to other processes)."""
    out = _block(fn(*args))  # compile
    ts, cs = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        out = _block(fn(*args))
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    if key is not None:
        _CPU_TIMES[key] = statistics.median(cs)
    return statistics.median(ts), out


def profile_jaxdem(kind, bed, dtype, rolling, repeats=5, pair_capacity=None, scan_steps=50):
    """Time the parts of one step separately (jitted sub-functions, median of ``repeats`` calls):
    integration (half kicks + drift + sphere positions), neighbour build, history remap, contact
    forces (pairs + walls + gravity; and without walls), the full step in a ``lax.scan``."""
    import jax
    import jax.numpy as jnp

    from jaxdem.physics import forces as F
    from jaxdem.physics import neighbors as NB
    from jaxdem import simulation as SIM
    from jaxdem.physics.walls import make_walls

    sim, params, state = make_system(kind, bed, dtype, 1, rolling, pair_capacity)
    cfg = sim.config
    pb = SIM.broadcast_params(params, 1, sim.dtype)
    bodies = sim.bodies(1)
    res = {}

    from jaxdem.physics.integrate import drift, kick

    def integration(s, b, p):
        # both half kicks, the drift (translation + free rigid rotation) and the sphere centres
        def one(s1, b1, p1):
            mass = p1.particle.density * b1.volume
            inertia = p1.particle.density * b1.inertia
            vel, L = kick(s1.vel, s1.angmom, s1.force, s1.torque, mass, 0.5 * cfg.dt)
            pos, quat = drift(s1.pos, vel, s1.quat, L, inertia, cfg.dt)
            vel, L = kick(vel, L, s1.force, s1.torque, mass, 0.5 * cfg.dt)
            return (pos, quat, vel, L), F.sphere_positions(pos, quat, b1)
        return jax.vmap(one)(s, b, p)
    t, (_, xs) = _median_time(jax.jit(integration), (state, bodies, pb), repeats, "integration")
    res["integration"] = t

    def build(xs, b):
        return jax.vmap(lambda x, r, bb: NB.build_pairs(
            x, r, bb, lower=cfg.grid_lower, cell_size=cfg.cell_size, shape=cfg.grid_shape,
            max_per_cell=cfg.max_per_cell, skin=cfg.skin, capacity=cfg.pair_capacity))(
                xs, b.sphere_radius, b.sphere_body)
    t, (ni, nj, nn, _) = _median_time(jax.jit(build), (xs, bodies), repeats, "neighbour_build")
    res["neighbour_build"] = t

    S = xs.shape[1]

    def remap(oi, oj, on, ni, nj, nn, ht, hr):
        def one(oi, oj, on, ni, nj, nn, ht, hr):
            old = NB.pair_keys(oi, oj, on, S)
            new = NB.pair_keys(ni, nj, nn, S)
            return NB.remap_history(old, new, S * S, ht, hr)
        return jax.vmap(one)(oi, oj, on, ni, nj, nn, ht, hr)
    nb = state.nbr
    t, _ = _median_time(jax.jit(remap), (nb.i, nb.j, nb.n_pairs, ni, nj, nn, state.hist_t, state.hist_r), repeats,
                        "history_remap")
    res["history_remap"] = t

    def forces(s, xs, b, p):
        return jax.vmap(lambda s1, x1, b1, p1: F.compute_forces(cfg, s1, x1, b1, p1))(s, xs, b, p)
    t, _ = _median_time(jax.jit(forces), (state, xs, bodies, pb), repeats, "contact_forces")
    res["contact_forces"] = t

    # the same without walls: pair contacts + gravity only
    p_nowall = params.replace(walls=make_walls())
    pbn = SIM.broadcast_params(p_nowall, 1, sim.dtype)
    zw = jnp.zeros((1, 0, S, 3), sim.dtype)
    s_nowall = state.replace(wall_hist_t=zw, wall_hist_r=zw, wall_offset=jnp.zeros((1, 0, 3), sim.dtype))
    t, _ = _median_time(jax.jit(forces), (s_nowall, xs, bodies, pbn), repeats, "pair_forces_only")
    res["pair_forces_only"] = t

    def steps_fn(s, b, p):
        def body(s1, _):
            return SIM.batched_step(cfg, s1, b, p), None
        return jax.lax.scan(body, s, None, length=scan_steps)[0]
    t, _ = _median_time(jax.jit(steps_fn), (state, bodies, pb), max(2, repeats // 2), "full_step")
    res["full_step"] = t / scan_steps
    _CPU_TIMES["full_step"] /= scan_steps
    res["cpu_s"] = dict(_CPU_TIMES)
    res["n_pairs"] = int(np.asarray(nn)[0])
    res["pair_capacity"] = cfg.pair_capacity
    res["spheres"] = S
    return res


def contacts_per_sphere(kind, bed, rolling):
    """Mean number of touching contacts (pairs x 2 / spheres, plus walls) in jaxdem's bed."""
    import jax

    from jaxdem.physics.walls import wall_geometry

    sim, params, state = make_system(kind, bed, "float32", 1, rolling)
    xs = sim.sphere_positions(state)[0]
    rad = np.asarray(sim.bodies_np.sphere_radius)
    i = np.asarray(state.nbr.i)[0]
    j = np.asarray(state.nbr.j)[0]
    n = int(np.asarray(state.nbr.n_pairs)[0])
    i, j = i[:n], j[:n]
    d = np.linalg.norm(xs[i] - xs[j], axis=1)
    pairs = int(np.sum(d < rad[i] + rad[j]))
    wd, _, _ = wall_geometry(jax.tree.map(np.asarray, params.walls), np.zeros((params.walls.n_walls, 3)),
                             np.asarray(xs), rad)
    walls = int(np.sum(np.asarray(wd) > 0))
    S = xs.shape[0]
    return dict(pair=2 * pairs / S, wall=walls / S, listed_pairs_per_sphere=n / S)


# ---- main ----------------------------------------------------------------------------------------

def fmt(x):
    return "n/a" if x is None else f"{x:.3g}"


def spread(r):
    return f"[{min(r):.3g} .. {max(r):.3g}]" if r else ""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=20000, help="timed steps per code and variant (default 20000)")
    ap.add_argument("--liggghts-steps", type=int, default=None, help="timed LIGGGHTS steps (default: --steps)")
    ap.add_argument("--warmup", type=int, default=1000, help="LIGGGHTS warm-up steps before timing")
    ap.add_argument("--blocks", type=int, default=5, help="timed blocks per run; rates are medians over blocks")
    ap.add_argument("--batch", type=int, default=4, help="batch size of the batched jaxdem variant")
    ap.add_argument("--kinds", default="spheres,clumps", help="comma list of: spheres, clumps")
    ap.add_argument("--ranks", default="1,2", help="LIGGGHTS MPI rank counts (comma list)")
    ap.add_argument("--variants", default="float32,float64,batch,float32-tight,float32-dense",
                    help="jaxdem variants (comma list of " + ", ".join(VARIANTS) + ")")
    ap.add_argument("--rolling", default="cdt", choices=("cdt", "edem", "none"),
                    help="jaxdem rolling model (cdt = LIGGGHTS' model, the like-for-like default)")
    ap.add_argument("--pair-capacity", type=int, default=None,
                    help="jaxdem pair-list capacity (default: jaxdem's own estimate)")
    ap.add_argument("--skin", type=float, default=SKIN,
                    help=f"jaxdem neighbour skin in m (default {SKIN:g}, as LIGGGHTS; an experiment knob)")
    ap.add_argument("--contact-block", type=int, default=None,
                    help="jaxdem near-contact kernel block (entries per loop iteration; default jaxdem's)")
    ap.add_argument("--contact-skin", type=float, default=None,
                    help="jaxdem near-contact skin in m (default jaxdem's, 0.1 x the largest radius)")
    ap.add_argument("--no-liggghts", action="store_true", help="skip LIGGGHTS even if installed")
    ap.add_argument("--no-profile", action="store_true", help="skip the jaxdem profile")
    ap.add_argument("--save-beds", action="store_true", help=f"write the LIGGGHTS beds to {BEDS_NPZ.name}")
    ap.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    args = ap.parse_args(argv)
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    for k in kinds:
        if k not in KINDS:
            raise SystemExit(f"--kinds: {k!r} is not one of {KINDS}")
    ranks = [int(r) for r in args.ranks.split(",") if r.strip()]
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    lsteps = args.liggghts_steps or args.steps
    if not args.skin > 0:
        raise SystemExit(f"--skin={args.skin!r} is out of range: allowed > 0 m")
    JAXDEM_SKIN[0] = args.skin
    if args.contact_block is not None:
        JAXDEM_NEAR["contact_block"] = args.contact_block
    if args.contact_skin is not None:
        JAXDEM_NEAR["contact_skin"] = args.contact_skin
    if args.steps < args.blocks:
        raise SystemExit(f"--steps={args.steps} is out of range: allowed >= --blocks ({args.blocks})")

    import jax

    exe = None if args.no_liggghts else find_liggghts()
    log(f"machine: {os.cpu_count()} CPUs; load average {os.getloadavg()[0]:.2f} (other processes share the cores)")
    log(f"jax {jax.__version__} on {jax.devices()[0].platform} ({jax.devices()[0].device_kind})")
    if exe is None:
        log("LIGGGHTS: " + ("skipped (--no-liggghts)" if args.no_liggghts else
                            "NOT FOUND (apt-get install -y liggghts); timing jaxdem only"))
    else:
        log(f"LIGGGHTS: {exe} ({liggghts_version(exe)})")
    import jaxdem

    src = Path(jaxdem.__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                cwd=ROOT).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "jaxdem"], capture_output=True, text=True,
                               cwd=ROOT).stdout.strip() != ""
    except OSError:
        commit, dirty = "unknown", None
    if src == ROOT / "jaxdem":
        log(f"jaxdem from the checkout (HEAD {commit}" + (", jaxdem/ has uncommitted changes)" if dirty else ")"))
    else:
        log(f"jaxdem from {src} (NOT the checkout, whose HEAD is {commit})")
    report = {"machine": dict(cpus=os.cpu_count(), platform=jax.devices()[0].platform,
                              device=str(jax.devices()[0].device_kind), load_average=os.getloadavg()),
              "jaxdem_source": str(src), "git_head": commit, "liggghts": liggghts_version(exe) if exe else None,
              "steps": args.steps, "liggghts_steps": lsteps, "blocks": args.blocks, "jaxdem_skin_m": args.skin}
    beds = {}
    for kind in kinds:
        log(f"\n=== {kind}: settled bed in a 36 mm cylinder, dt = {DT:g} s ===")
        bed = load_bed(kind, exe)
        beds[kind] = bed
        log(f"bed: {bed['pos'].shape[0]} bodies from {bed['source']}"
            + (f" (template fit error {bed['fit_error_m']:.2g} m)" if "fit_error_m" in bed else ""))
        r = {"bodies": int(bed["pos"].shape[0])}
        try:
            cps = contacts_per_sphere(kind, bed, args.rolling)
            r["jaxdem_contacts_per_sphere"] = cps
            log(f"jaxdem bed: {cps['pair']:.2f} sphere-sphere + {cps['wall']:.2f} wall contacts per sphere, "
                f"{cps['listed_pairs_per_sphere']:.2f} listed pairs per sphere (skin {JAXDEM_SKIN[0] * 1e3:g} mm)")
        except Exception as e:  # noqa: BLE001
            log(f"jaxdem contact count failed: {e!r}")

        lig = {}
        if exe is not None:
            for np_ in ranks:
                try:
                    t = time_liggghts(exe, kind, np_, lsteps, args.warmup, args.blocks)
                except Exception as e:  # noqa: BLE001
                    log(f"LIGGGHTS {np_} rank(s): FAILED: {e}")
                    lig[np_] = {"error": str(e)}
                    continue
                lig[np_] = t
                log(f"LIGGGHTS {np_} rank(s): {t['sphere_steps_per_s']:.3g} sphere-steps/s (median of "
                    f"{len(t['block_sphere_steps_per_s'])} blocks {spread(t['block_sphere_steps_per_s'])}; "
                    f"Loop time {t['loop_time_s']:.1f} s for {t['steps']} steps = "
                    f"{t['total_sphere_steps_per_s']:.3g}; {fmt(t['sphere_steps_per_cpu_s'])} per CPU-second); "
                    f"{t['contacts_per_sphere']:.2f} contacts/sphere")
        r["liggghts"] = {str(k): v for k, v in lig.items()}
        ok = [v["sphere_steps_per_s"] for v in lig.values() if "sphere_steps_per_s" in v]
        best_lig = max(ok) if ok else None

        jd = {}
        for var in variants:
            if var not in VARIANTS:
                raise SystemExit(f"--variants: {var!r} is not one of {VARIANTS}")
            dtype = "float64" if var == "float64" else "float32"
            batch = args.batch if var == "batch" else 1
            if dtype == "float64":
                jax.config.update("jax_enable_x64", True)
            try:
                t = time_jaxdem(kind, bed, dtype, batch, args.steps, args.blocks, args.rolling, args.pair_capacity,
                                tight=(var == "float32-tight"), dense=(var == "float32-dense"))
            except Exception as e:  # noqa: BLE001
                log(f"jaxdem {var}: FAILED: {e!r}")
                jd[var] = {"error": repr(e)}
                continue
            finally:
                if dtype == "float64":
                    jax.config.update("jax_enable_x64", False)
            jd[var] = t
            log(f"jaxdem {var:13s} (batch {batch}, {dtype}): {t['sphere_steps_per_s']:.3g} sphere-steps/s "
                f"(median of {args.blocks} blocks {spread(t['block_sphere_steps_per_s'])}; "
                f"{fmt(t['sphere_steps_per_cpu_s'])} per CPU-second; "
                f"{t['steps']} steps, {t['rebuilds']} rebuilds, warm-up+compile {t['warmup_s']:.1f} s, "
                f"pairs {t['n_pairs']} / capacity {t['pair_capacity']}, near contacts {t['near_contacts']}, "
                f"KE {t['kinetic_energy_J']:.2g} J)")
        r["jaxdem"] = jd
        best_jd = max([v["sphere_steps_per_s"] for v in jd.values() if "sphere_steps_per_s" in v], default=None)
        f32 = jd.get("float32", {}).get("sphere_steps_per_s")
        r["jaxdem_sphere_steps_per_s"] = f32 if f32 is not None else best_jd
        r["jaxdem_best_sphere_steps_per_s"] = best_jd
        r["liggghts_sphere_steps_per_s"] = best_lig
        r["ratio"] = (r["jaxdem_sphere_steps_per_s"] / best_lig
                      if best_lig and r["jaxdem_sphere_steps_per_s"] else None)
        r["ratio_best"] = best_jd / best_lig if best_lig and best_jd else None
        # per CPU-second (load-independent on a shared machine): jaxdem float32 against LIGGGHTS 1 rank
        jc = jd.get("float32", {}).get("sphere_steps_per_cpu_s")
        lc = lig.get(1, {}).get("sphere_steps_per_cpu_s")
        r["jaxdem_sphere_steps_per_cpu_s"], r["liggghts_sphere_steps_per_cpu_s"] = jc, lc
        r["ratio_cpu"] = jc / lc if jc and lc else None
        log(f"ratio jaxdem float32 / LIGGGHTS best: {fmt(r['ratio'])}; "
            f"best jaxdem variant / LIGGGHTS best: {fmt(r['ratio_best'])}; "
            f"per CPU-second, jaxdem float32 / LIGGGHTS 1 rank: {fmt(r['ratio_cpu'])}")

        if not args.no_profile:
            try:
                p = profile_jaxdem(kind, bed, "float32", args.rolling, pair_capacity=args.pair_capacity)
                r["jaxdem_profile_s_per_call"] = p
                tot = p["full_step"]
                ctot = p["cpu_s"]["full_step"]
                log(f"jaxdem profile (float32, batch 1, {p['spheres']} spheres, {p['n_pairs']} listed pairs, "
                    f"capacity {p['pair_capacity']}), per call, median wall ms and median CPU ms:")
                for key in ("integration", "contact_forces", "pair_forces_only", "neighbour_build",
                            "history_remap", "full_step"):
                    c = p["cpu_s"][key]
                    log(f"  {key:18s} wall {p[key] * 1e3:8.3f} ms ({p[key] / tot * 100:5.1f} % of a step)   "
                        f"CPU {c * 1e3:8.3f} ms ({c / ctot * 100:5.1f} %)")
                nb = r["jaxdem"].get("float32", {})
                if nb.get("steps") and nb.get("rebuilds") is not None:
                    per = (p["neighbour_build"] + p["history_remap"]) * nb["rebuilds"] / nb["steps"]
                    log(f"  rebuild cost amortised over the timed float32 run ({nb['rebuilds']} rebuilds / "
                        f"{nb['steps']} steps): {per * 1e3:.3f} ms per step")
            except Exception as e:  # noqa: BLE001
                log(f"jaxdem profile failed: {e!r}")
        report[kind] = r

    if args.save_beds and exe is not None:
        save_beds_npz(beds)
        log(f"wrote {BEDS_NPZ}")
    sp = report.get("spheres", {})
    summary = {"jaxdem_sphere_steps_per_s": sp.get("jaxdem_sphere_steps_per_s"),
               "liggghts_sphere_steps_per_s": sp.get("liggghts_sphere_steps_per_s"),
               "ratio": sp.get("ratio"),
               "jaxdem_sphere_steps_per_cpu_s": sp.get("jaxdem_sphere_steps_per_cpu_s"),
               "liggghts_sphere_steps_per_cpu_s": sp.get("liggghts_sphere_steps_per_cpu_s"),
               "ratio_cpu": sp.get("ratio_cpu")}
    if "clumps" in report:
        cl = report["clumps"]
        summary.update({"clumps_jaxdem_sphere_steps_per_s": cl.get("jaxdem_sphere_steps_per_s"),
                        "clumps_liggghts_sphere_steps_per_s": cl.get("liggghts_sphere_steps_per_s"),
                        "clumps_ratio": cl.get("ratio"), "clumps_ratio_cpu": cl.get("ratio_cpu")})
    report.update(summary)
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "settled_bed.json").write_text(json.dumps(report, indent=1, default=float))
    log(f"\nsummary: jaxdem {fmt(summary['jaxdem_sphere_steps_per_s'])} vs LIGGGHTS "
        f"{fmt(summary['liggghts_sphere_steps_per_s'])} sphere-steps/s, ratio {fmt(summary['ratio'])}"
        f" (full report: {(OUT / 'settled_bed.json').relative_to(ROOT)})")
    if args.json:
        print(json.dumps(report, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
