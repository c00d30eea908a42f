"""Torque-level twin of jaxdem's rolling models with LIGGGHTS 3.8 (issue #35): the same inputs in both codes.

    python studies/rolling_twin.py [--cases static rolling seed] [--out studies/results/rolling_twin]

Cases (every value of both codes from :data:`MATERIAL` and the case's own numbers; LIGGGHTS's dumps are read
at every ``every``-th step in full double precision):

* ``static``: bodies held still (no integrator in LIGGGHTS; in jaxdem the force pipeline called step after step
  on a frozen state, histories carried) with imposed angular velocities (LIGGGHTS ``set atom k omegax ...``,
  which stay as set without an integrator): two spheres of unequal radii under a fixed overlap (the load) with
  a relative ROLL (w_rel perpendicular to the normal), a relative TWIST (w_rel along the normal) and a MIXED
  spin, and a sphere pressed into the plate (the wall branch). The friction is 0, so each sphere's torque is
  its rolling torque alone. Compared: the torque per step.
* ``rolling``: one sphere rolling without slip on the plate (v0, w0 = v0 / r) until it stops. Compared: torque,
  angular velocity and position per dumped step, and the stopping distance (also against the analytic
  d = 7 v0^2 / (10 mu_r g) of a constant rolling torque mu_r m g r).
* ``seed``: one nine-sphere seed (:func:`~jaxdem.physics.shapes.green_onion_seed`) dropped with a spin onto the
  plate, rolling and coming to rest. LIGGGHTS gets jaxdem's exact mass, inertia and COM (``mass``,
  ``inertia_tensor``, ``use_density`` of ``fix particletemplate/multisphere``; otherwise it estimates them by Monte
  Carlo). Compared: the body's angular velocity and COM per dumped step, the stopping distance.

Model pairs (:data:`LIGGGHTS_MODEL`): jaxdem ``cdt`` = LIGGGHTS ``cdt torsionTorque on`` (jaxdem's w / |w| needs
``rolling_omega_reg`` -> 0 to be LIGGGHTS' unregularised direction: the twin runs at :data:`OMEGA_REG`),
``cdt_notorsion`` = LIGGGHTS ``cdt`` (its default torsionTorque off), ``epsd2`` = ``epsd2``, ``epsd`` =
``epsd`` with ``coefficientRollingViscousDamping`` 0 (jaxdem's epsd has no dashpot). The differences the
twin finds, term by term, are in ``docs/jaxdem.md`` ("Rolling resistance against LIGGGHTS, torque by torque").
Writes ``<out>/summary.json`` (a run of some cases or models updates the others' entries there) and
``<out>/report.md``.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: jaxdem rolling model -> the LIGGGHTS 3.8 ``rolling_friction`` words of the same model
LIGGGHTS_MODEL = {"cdt": "cdt torsionTorque on", "cdt_notorsion": "cdt", "epsd": "epsd", "epsd2": "epsd2"}
#: rad/s: jaxdem's regularisation of w / |w| in the twin (LIGGGHTS has none)
OMEGA_REG = 1e-200
#: the seed material, the steel plate, the contact coefficients of both codes
MATERIAL = dict(density=1000.0, youngs_modulus=1e7, poisson_ratio=0.3, wall_youngs=2e11, wall_poisson=0.3,
                restitution=0.5, friction=0.5, rolling_friction=0.1)
G = 9.81
#: static cases: name -> (w_1, w_2) rad/s (sphere 1 at the origin, r 1 mm; sphere 2 on +x, r 0.8 mm)
STATIC_SPINS = {"roll": ((0.0, 3.0, 1.0), (0.0, -1.0, 0.0)), "twist": ((5.0, 0.0, 0.0), (-1.0, 0.0, 0.0)),
                "mixed": ((3.0, 4.0, 0.0), (0.0, 0.0, 0.0))}
R1, R2, OVERLAP = 1e-3, 0.8e-3, 2e-5
#: s: the static cases' history increment per model (the spring models reach their cap mu_r R* F_n at ~step 25 of
#: :data:`STATIC_STEPS`, so both branches are compared)
STATIC_DT = {"cdt": 1e-6, "cdt_notorsion": 1e-6, "epsd2": 4e-5, "epsd": 2e-3}
STATIC_STEPS = 40


def wall_spin_factor(radius: float = R1, overlap: float = OVERLAP) -> float:
    """LIGGGHTS 3.8's wall contacts feed the rolling models w (r - d/2) / (r - d) (``surface_model_default.h``:
    ``wr = cr * omega_i * rinv``, cr = r - d/2, rinv = 1 / (r - d), the arm used for the tangential velocity)
    instead of w: the spring models' increments at a wall are this factor larger than jaxdem's (cdt only takes
    the direction, so it is unaffected); pair contacts use w_i - w_j as jaxdem."""
    return (radius - 0.5 * overlap) / (radius - overlap)


# ---- LIGGGHTS -------------------------------------------------------------------------------------

def liggghts_header(model: str, dt: float, friction: float, half: float = 0.01, lo_z: float = -0.005,
                    rolling_friction: float | None = None) -> list:
    """The common start of every twin input: box, materials (type 1 particle, type 2 steel), Hertz with history
    and the rolling model ``model`` (a jaxdem name, :data:`LIGGGHTS_MODEL`), the zplane wall at z = 0."""
    m = MATERIAL
    mu, mur, e = friction, m["rolling_friction"] if rolling_friction is None else rolling_friction, m["restitution"]
    lig, *settings = LIGGGHTS_MODEL[model].split(" ", 1)
    settings = (" " + settings[0]) if settings else ""
    return ["atom_style granular", "atom_modify map array", "boundary f f f", "newton off",
            "communicate single vel yes", "units si",
            f"region box block {-half} {half} {-half} {half} {lo_z} {half} units box", "create_box 2 box",
            "neighbor 0.0002 bin", "neigh_modify delay 0", "soft_particles yes", "hard_particles yes",
            f"fix m1 all property/global youngsModulus peratomtype {_f(m['youngs_modulus'])} {_f(m['wall_youngs'])}",
            f"fix m2 all property/global poissonsRatio peratomtype {_f(m['poisson_ratio'])} {_f(m['wall_poisson'])}",
            f"fix m3 all property/global coefficientRestitution peratomtypepair 2 {e} {e} {e} {e}",
            f"fix m4 all property/global coefficientFriction peratomtypepair 2 {mu} {mu} {mu} {mu}",
            f"fix m5 all property/global coefficientRollingFriction peratomtypepair 2 {mur} {mur} {mur} {mur}",
            "fix m6 all property/global coefficientRollingViscousDamping peratomtypepair 2 0 0 0 0",
            f"pair_style gran model hertz tangential history rolling_friction {lig}{settings}", "pair_coeff * *",
            f"timestep {_f(dt)}",
            f"fix wall all wall/gran model hertz tangential history rolling_friction {lig} primitive type 2 "
            f"zplane 0.0{settings}"]


def _f(v) -> str:
    """A float as LIGGGHTS reads it back to the same double (repr of a Python float)."""
    return repr(float(v))


def dump_lines(every: int, name: str = "twin.dump", extra: str = "") -> list:
    """A per-atom dump every ``every`` steps in full double precision (id, x, v, omega, f, torque)."""
    cols = "id x y z vx vy vz omegax omegay omegaz fx fy fz tqx tqy tqz" + (" " + extra if extra else "")
    fmt = " ".join(["%d"] + ["%.17g"] * (len(cols.split()) - 1))
    return [f"dump d all custom {every} {name} {cols}", f'dump_modify d format "{fmt}" sort id']


def read_frames(path) -> dict:
    """Every snapshot of a custom dump: {"step": (T,), column: (T, n)} (atoms sorted by id)."""
    steps, frames, cols = [], [], None
    lines = Path(path).read_text().splitlines()
    k = 0
    while k < len(lines):
        if lines[k].startswith("ITEM: TIMESTEP"):
            steps.append(int(lines[k + 1]))
            n = int(lines[k + 3])
            cols = lines[k + 8].split()[2:]
            frames.append(np.array([[float(v) for v in ln.split()] for ln in lines[k + 9:k + 9 + n]]))
            k += 9 + n
        else:
            k += 1
    out = {"step": np.array(steps)}
    for c, name in enumerate(cols or []):
        out[name] = np.stack([f[:, c] for f in frames])
    return out


def run_liggghts(lines: list, files: dict | None = None, exe: str = "liggghts", timeout: float = 120) -> dict:
    """Run an input (``lines``) in a temporary folder with ``files`` (name -> text) beside it; the frames of
    its ``twin.dump``. Raises RuntimeError with the log's tail if LIGGGHTS fails."""
    with tempfile.TemporaryDirectory(prefix="rolling_twin_") as d:
        for name, text in (files or {}).items():
            (Path(d) / name).write_text(text)
        (Path(d) / "twin.in").write_text("\n".join(lines) + "\n")
        r = subprocess.run([exe, "-in", "twin.in", "-log", "twin.log", "-echo", "none"], cwd=d,
                           capture_output=True, text=True, errors="replace", timeout=timeout,
                           stdin=subprocess.DEVNULL)
        log = (Path(d) / "twin.log").read_text(errors="replace") if (Path(d) / "twin.log").exists() else ""
        if r.returncode or "ERROR" in log or not (Path(d) / "twin.dump").exists():
            raise RuntimeError(f"LIGGGHTS failed (rc {r.returncode}):\n{(log + r.stdout + r.stderr)[-3000:]}")
        return read_frames(Path(d) / "twin.dump")


def _atom(k: int, x, r: float, atom_type: int = 1) -> list:
    return [f"create_atoms {atom_type} single {_f(x[0])} {_f(x[1])} {_f(x[2])} units box",
            f"set atom {k} diameter {_f(2 * r)} density {_f(MATERIAL['density'])}"]


def _motion(k: int, v=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0)) -> list:
    """Atom ``k``'s velocity ``v`` (m/s) and angular velocity ``w`` (rad/s), set exactly."""
    return [f"set atom {k} vx {_f(v[0])} vy {_f(v[1])} vz {_f(v[2])} omegax {_f(w[0])} omegay {_f(w[1])} "
            f"omegaz {_f(w[2])}"]


def static_pair_positions():
    """Centres (2, 3) m of the static pair: overlap OVERLAP along +x."""
    return np.array([[0.0, 0.0, 0.0], [R1 + R2 - OVERLAP, 0.0, 0.0]])


def liggghts_static(model: str, case: str, steps: int, dt: float, exe: str = "liggghts") -> dict:
    """The frames of a static case (``case`` in :data:`STATIC_SPINS`, or ``"wall"``: sphere 1 pressed
    OVERLAP into the plate spinning at STATIC_SPINS["mixed"][0])."""
    lines = liggghts_header(model, dt, friction=0.0)
    if case == "wall":
        x = np.array([0.0, 0.0, R1 - OVERLAP])
        lines += _atom(1, x, R1) + _motion(1, w=STATIC_SPINS["mixed"][0])
    else:
        xs = static_pair_positions()
        (w1, w2), radii = STATIC_SPINS[case], (R1, R2)
        for k in (0, 1):
            lines += _atom(k + 1, xs[k] + [0, 0, 0.003], radii[k])
        lines += _motion(1, w=w1) + _motion(2, w=w2)
    return run_liggghts(lines + dump_lines(1) + [f"run {steps}"], exe=exe)


# ---- jaxdem ---------------------------------------------------------------------------------------

#: suffix of the study-only jaxdem models that feed the spring models LIGGGHTS' wall spin (:func:`wall_spin_factor`)
WALL_SPIN = "+liggghts_wall_spin"
#: jaxdem's tangential model that is LIGGGHTS 3.8's ``tangential history`` term by term
LIGGGHTS_TANGENTIAL = "mindlin_liggghts"


def register_wall_spin_models() -> tuple:
    """Register ``epsd`` and ``epsd2`` + :data:`WALL_SPIN` (replacing them if present): the model with w_i x
    (r - d/2) / (r - d) at wall contacts, LIGGGHTS' input to its rolling models there. Study-only models, never
    built in: they exist to show that this term is the whole wall difference. Returns their names."""
    from jaxdem.physics.contact import rolling

    def wrap(base):
        def torque(c, p, nf, hist, dt, omega_reg):
            if c.arm_j is None:
                f = (c.rad_i - 0.5 * c.delta) / (c.rad_i - c.delta)
                c = c._replace(w_i=c.w_i * f[..., None])
            return base(c, p, nf, hist, dt, omega_reg)
        return torque

    names = []
    for name in ("epsd", "epsd2"):
        rolling.register(name + WALL_SPIN, wrap(rolling.ROLLING_REGISTRY[name].torque), replace=True)
        names.append(name + WALL_SPIN)
    return tuple(names)

def jaxdem_params(friction: float, rolling_friction: float | None = None, gravity=(0.0, 0.0, 0.0)):
    """jaxdem Params of :data:`MATERIAL` (pp and pw alike) with the zplane wall."""
    from jaxdem.physics.materials import Material
    from jaxdem.physics.walls import make_walls
    from jaxdem.simulation import Params

    m = MATERIAL
    mur = m["rolling_friction"] if rolling_friction is None else rolling_friction
    return Params.create(walls=make_walls(planes=[dict(point=(0, 0, 0), normal=(0, 0, 1))]),
                         wall_material=Material(7850.0, m["wall_youngs"], m["wall_poisson"]), gravity=gravity,
                         density=m["density"], youngs_modulus=m["youngs_modulus"], poisson_ratio=m["poisson_ratio"],
                         restitution_pp=m["restitution"], friction_pp=friction, rolling_friction_pp=mur,
                         restitution_pw=m["restitution"], friction_pw=friction, rolling_friction_pw=mur)


def _simulation(bodies, model: str, dt: float, half: float = 0.01, tangential: str = "mindlin"):
    from jaxdem.simulation import Simulation

    return Simulation.create(bodies, dt=dt, domain=((-half, -half, -0.005), (half, half, half)), dtype="float64",
                             rolling_model=model, rolling_omega_reg=OMEGA_REG, tangential_model=tangential)


_FORCES: dict = {}


def jaxdem_static(model: str, case: str, steps: int, dt: float, omegas) -> np.ndarray:
    """Torques (steps, n, 3) N m of the frozen bodies of a static case, each step one history increment;
    ``omegas`` (n, 3): the angular velocities LIGGGHTS dumped (rad/s)."""
    import jax
    import jax.numpy as jnp

    from jaxdem.physics.forces import compute_forces
    from jaxdem.physics.shapes import sphere
    from jaxdem.physics.state import Bodies
    from jaxdem.simulation import broadcast_params

    if case == "wall":
        bodies, x = Bodies.from_templates(sphere(R1), n=1), np.array([[0.0, 0.0, R1 - OVERLAP]])
    else:
        bodies, x = Bodies.from_templates(sphere(R1), scales=[1.0, R2 / R1]), static_pair_positions() + [0, 0, 0.003]
    sim = _simulation(bodies, model, dt)
    prm = jaxdem_params(0.0)
    state = sim.init_state(prm, x, angular_velocities=np.asarray(omegas), batch=1)
    pb, b = broadcast_params(prm, 1, jnp.float64), sim.bodies(1)
    xs = jnp.asarray(sim.sphere_positions(state))
    cfg = sim.config
    if cfg not in _FORCES:  # one compiled force evaluation per Config (the pair cases share theirs)
        _FORCES[cfg] = jax.jit(jax.vmap(lambda s, x1, b1, p1: compute_forces(cfg, s, x1, b1, p1)))
    fn = _FORCES[cfg]
    out = []
    for _ in range(steps):
        f, t, ht, hr, wht, whr = fn(state, xs, b, pb)
        state = state.replace(hist_t=ht, hist_r=hr, wall_hist_t=wht, wall_hist_r=whr)
        out.append(np.asarray(t[0]))
    return np.stack(out)


def static_case(model: str, case: str, steps: int = STATIC_STEPS, dt: float | None = None,
                exe: str = "liggghts", wall_spin: bool = False) -> dict:
    """LIGGGHTS and jaxdem torques of one static case, steps 1..steps (LIGGGHTS' step 0 is its setup, which
    evaluates a rolling-spring increment without storing it): {"liggghts", "jaxdem": (steps, n, 3), "omega"};
    ``wall_spin``: jaxdem's spring model fed LIGGGHTS' wall spin (:func:`register_wall_spin_models`)."""
    dt = STATIC_DT[model] if dt is None else dt
    fr = liggghts_static(model, case, steps, dt, exe)
    omega = np.stack([fr["omegax"][-1], fr["omegay"][-1], fr["omegaz"][-1]], -1)
    lig = np.stack([fr["tqx"], fr["tqy"], fr["tqz"]], -1)[1:]
    if wall_spin:
        register_wall_spin_models()
    jd = jaxdem_static(model + (WALL_SPIN if wall_spin else ""), case, steps, dt, omega)
    return {"liggghts": lig, "jaxdem": jd, "omega": omega}


def relative_difference(a, b) -> float:
    """max |a - b| / max |b| (0 where both are zero)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = float(np.max(np.abs(b)))
    return float(np.max(np.abs(a - b)) / scale) if scale > 0 else float(np.max(np.abs(a)))


# ---- a sphere rolling to rest on the plate ---------------------------------------------------------

#: the rolling case: sphere radius (m), v0 (m/s), rolling friction, time step (s), steps, dump interval
ROLLING = dict(radius=1e-3, v0=0.05, rolling_friction=0.3, dt=2e-5, steps=1500, every=10)


def resting_overlap(radius: float, density: float | None = None) -> float:
    """The Hertz overlap (m) of a sphere of :data:`MATERIAL` resting on the steel plate under gravity."""
    m = MATERIAL
    mass = (m["density"] if density is None else density) * 4 / 3 * np.pi * radius**3
    e_w = 1 / ((1 - m["poisson_ratio"] ** 2) / m["youngs_modulus"] + (1 - m["wall_poisson"] ** 2) / m["wall_youngs"])
    return (3 * mass * G / (4 * e_w * np.sqrt(radius))) ** (2 / 3)


def analytic_stopping_distance(v0: float, rolling_friction: float) -> float:
    """Rolling without slip under a constant rolling torque mu_r m g r: m a = F_t, (2/5) m r^2 a / r =
    -r F_t - mu_r m g r, so a = -5/7 mu_r g and d = v0^2 / (2 |a|) = 7 v0^2 / (10 mu_r g) (m)."""
    return 7 * v0**2 / (10 * rolling_friction * G)


def rolling_start(case: dict = ROLLING):
    """(x0, v0, w0) (3,) each: resting on the plate, rolling without slip along +x."""
    r = case["radius"]
    return (np.array([0.0, 0.0, r - resting_overlap(r)]), np.array([case["v0"], 0.0, 0.0]),
            np.array([0.0, case["v0"] / r, 0.0]))


def liggghts_rolling(model: str, case: dict = ROLLING, exe: str = "liggghts") -> dict:
    """Frames of the rolling sphere in LIGGGHTS (nve/sphere, gravity)."""
    x0, v0, w0 = rolling_start(case)
    lines = liggghts_header(model, case["dt"], MATERIAL["friction"], rolling_friction=case["rolling_friction"])
    lines += _atom(1, x0, case["radius"]) + _motion(1, v0, w0)
    lines += ["fix integr all nve/sphere", f"fix grav all gravity {_f(G)} vector 0.0 0.0 -1.0"]
    lines += dump_lines(case["every"]) + [f"run {case['steps']}"]
    return run_liggghts(lines, exe=exe)


def _frames_vectors(fr: dict, names=("x", "v", "omega", "f", "tq")) -> dict:
    """{"x": (T, n, 3), ...} from a dump's columns (x y z, vx vy vz, omegax ..., fx ..., tqx ...)."""
    cols = {"x": ("x", "y", "z"), "v": ("vx", "vy", "vz"), "omega": ("omegax", "omegay", "omegaz"),
            "f": ("fx", "fy", "fz"), "tq": ("tqx", "tqy", "tqz")}
    return {k: np.stack([fr[c] for c in cols[k]], -1) for k in names}


def jaxdem_rolling(model: str, start, case: dict = ROLLING, torque0=None) -> dict:
    """The rolling sphere in jaxdem from ``start`` = (x0, v0, w0) as LIGGGHTS dumped them: {"x", "omega",
    "tq"} (T, 1, 3) at steps 0, every, 2 every, ... (the same frames as LIGGGHTS'). ``torque0`` (3,): the
    torque of the first half kick instead of jaxdem's own (LIGGGHTS' setup adds one rolling-spring increment
    to it without storing it; jaxdem's initial forces have none)."""
    from jaxdem.physics.shapes import sphere
    from jaxdem.physics.state import Bodies

    x0, v0, w0 = (np.asarray(a, float).reshape(1, 3) for a in start)
    sim = _simulation(Bodies.from_templates(sphere(case["radius"]), n=1), model, case["dt"])
    prm = jaxdem_params(MATERIAL["friction"], case["rolling_friction"], gravity=(0.0, 0.0, -G))
    state = sim.init_state(prm, x0, velocities=v0, angular_velocities=w0, batch=1)
    if torque0 is not None:
        state = state.replace(torque=state.torque.at[0, 0].set(np.asarray(torque0, float)))
    return _recorded_run(sim, state, prm, case)


def _recorded_run(sim, state, prm, case: dict) -> dict:
    """jaxdem's run of ``case["steps"]`` steps with body 0's position, angular velocity and torque recorded
    every ``case["every"]`` steps (the first frame the start): {"x", "omega", "tq"} (T, 1, 3)."""
    rec = {"x": [], "omega": [], "tq": []}

    def keep(s):
        rec["x"].append(np.asarray(s.pos[0]))
        rec["omega"].append(sim.angular_velocity(s, prm)[0])
        rec["tq"].append(np.asarray(s.torque[0]))

    keep(state)
    sim.run(state, prm, case["steps"], chunk=case["every"], callback=keep)
    return {k: np.stack(v) for k, v in rec.items()}


def rolling_case(model: str, case: dict = ROLLING, exe: str = "liggghts", same_setup: bool = False,
                 wall_spin: bool = False) -> dict:
    """Both codes' rolling sphere: {"liggghts", "jaxdem": {"x", "omega", "tq"} (T, 1, 3)}, the stopping
    distances (final x - x0, m) and the analytic one; ``same_setup``: jaxdem's first half kick with LIGGGHTS'
    setup torque (:func:`jaxdem_rolling`); ``wall_spin``: jaxdem's spring model fed LIGGGHTS' wall spin
    (:func:`register_wall_spin_models`; ``epsd``, ``epsd2`` only)."""
    lig = _frames_vectors(liggghts_rolling(model, case, exe), ("x", "v", "omega", "tq"))
    if wall_spin:
        register_wall_spin_models()
    jd = jaxdem_rolling(model + (WALL_SPIN if wall_spin else ""), (lig["x"][0], lig["v"][0], lig["omega"][0]), case,
                        torque0=lig["tq"][0, 0] if same_setup else None)
    return {"liggghts": lig, "jaxdem": jd, "stop_liggghts": float(lig["x"][-1, 0, 0] - lig["x"][0, 0, 0]),
            "stop_jaxdem": float(jd["x"][-1, 0, 0] - jd["x"][0, 0, 0]),
            "stop_analytic": analytic_stopping_distance(case["v0"], case["rolling_friction"])}


# ---- a nine-sphere seed rolling to rest on the plate -----------------------------------------------

#: the seed case: COM start (m), velocity (m/s), angular velocity (rad/s), time step (s), steps, dump interval
SEED = dict(x0=(0.0, 0.0, 0.0009), v0=(0.0, -0.03, 0.0), w0=(60.0, 0.0, 15.0), dt=4e-6, steps=12000, every=100)


def seed_template():
    from jaxdem.physics.shapes import green_onion_seed

    return green_onion_seed()


def liggghts_seed(model: str, case: dict = SEED, exe: str = "liggghts") -> dict:
    """Frames of the seed in LIGGGHTS (``fix multisphere``; inserted once by ``insert/pack`` in a 0.2 um box
    around x0, in the template's orientation, with v0 and w0; the frames start after the insertion step)."""
    from jaxdem.scenarios.lifted_cylinder.liggghts import template_text

    t, rho = seed_template(), MATERIAL["density"]
    mass, inertia = rho * t.volume, rho * np.asarray(t.inertia)
    x0, v, w = (np.asarray(case[k], float) for k in ("x0", "v0", "w0"))
    lo, hi = x0 - 1e-7, x0 + 1e-7
    lines = liggghts_header(model, case["dt"], MATERIAL["friction"])
    lines += [f"fix grav all gravity {_f(G)} vector 0.0 0.0 -1.0",
              f"fix pts1 all particletemplate/multisphere 15485867 atom_type 1 density constant {_f(rho)} nspheres "
              f"{len(t.radii)} ntry 100000 spheres file seed.multisphere scale 0.001 type 1 mass {_f(mass)} "
              f"inertia_tensor {_f(inertia[0])} 0.0 0.0 {_f(inertia[1])} 0.0 {_f(inertia[2])} use_density",
              "fix pdd1 all particledistribution/discrete/numberbased 32452843 1 pts1 1.0",
              f"region ins block {_f(lo[0])} {_f(hi[0])} {_f(lo[1])} {_f(hi[1])} {_f(lo[2])} {_f(hi[2])} units box "
              "volume_limit 1e-30",
              "fix ins all insert/pack seed 15485863 distributiontemplate pdd1 maxattempt 1000 insert_every once "
              f"overlapcheck yes all_in no orientation template vel constant {_f(v[0])} {_f(v[1])} {_f(v[2])} "
              f"omega constant {_f(w[0])} {_f(w[1])} {_f(w[2])} region ins particles_in_region 1 ntry_mc 1000",
              "fix ms all multisphere", "run 1", "unfix ins", "reset_timestep 0"]
    lines += dump_lines(case["every"]) + [f"run {case['steps']}"]
    return run_liggghts(lines, files={"seed.multisphere": template_text(t)}, exe=exe)


def body_pose(xs, template):
    """(COM (3,), rotation matrix (3, 3)) of a rigid body whose sphere centres are ``xs`` (k, 3), by the
    least-squares fit (Kabsch) of the template's offsets; raises ValueError if the fit is off by > 1e-9 m."""
    o = np.asarray(template.offsets)
    xc, oc = xs.mean(0), o.mean(0)
    u, _, vt = np.linalg.svd((o - oc).T @ (xs - xc))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    com = xc - rot @ oc
    resid = float(np.abs(com + o @ rot.T - xs).max())
    if resid > 1e-9:
        raise ValueError(f"the dumped spheres are not the template (fit residual {resid:.3g} m)")
    return com, rot


def seed_body_frames(fr: dict, template) -> dict:
    """The body of the seed frames: {"x" COM, "omega", "tq" (body torque about the COM: sum over spheres of
    (x_s - COM) x f_s + tq_s)} (T, 1, 3) each."""
    vec = _frames_vectors(fr)
    com, tq = [], []
    for k in range(len(fr["step"])):
        c, _ = body_pose(vec["x"][k], template)
        com.append(c)
        tq.append(np.sum(np.cross(vec["x"][k] - c, vec["f"][k]) + vec["tq"][k], 0))
    return {"x": np.stack(com)[:, None], "omega": vec["omega"][:, :1], "tq": np.stack(tq)[:, None],
            "v_spheres": vec["v"], "x_spheres": vec["x"]}


def jaxdem_seed(model: str, lig: dict, template, case: dict = SEED, tangential: str = "mindlin") -> dict:
    """The seed in jaxdem from LIGGGHTS' first frame (pose by :func:`body_pose`, COM velocity from the spheres'
    velocities, LIGGGHTS' angular velocity): {"x", "omega", "tq"} (T, 1, 3) at LIGGGHTS' frames."""
    from scipy.spatial.transform import Rotation

    from jaxdem.physics.state import Bodies

    com, rot = body_pose(lig["x_spheres"][0], template)
    w = lig["omega"][0, 0]
    v = np.mean(lig["v_spheres"][0] - np.cross(w, lig["x_spheres"][0] - com), 0)
    q = Rotation.from_matrix(rot).as_quat()  # x, y, z, w
    sim = _simulation(Bodies.from_templates(template, n=1), model, case["dt"], tangential=tangential)
    prm = jaxdem_params(MATERIAL["friction"], gravity=(0.0, 0.0, -G))
    state = sim.init_state(prm, com[None], quaternions=np.array([[q[3], q[0], q[1], q[2]]]), velocities=v[None],
                           angular_velocities=w[None], batch=1)
    return _recorded_run(sim, state, prm, case)


def first_contact_frame(lig: dict) -> int:
    """The first frame at which LIGGGHTS' body torque is not zero (the end of the free flight)."""
    touching = np.flatnonzero(np.abs(lig["tq"][:, 0]).max(-1) > 0)
    return int(touching[0]) if len(touching) else len(lig["tq"])


def seed_case(model: str, case: dict = SEED, exe: str = "liggghts", liggghts_terms: bool = False) -> dict:
    """Both codes' seed: {"liggghts", "jaxdem": {"x", "omega", "tq"} (T, 1, 3)} and the stopping distances
    (horizontal COM travel from the first frame to the last, m); ``liggghts_terms``: jaxdem with LIGGGHTS'
    tangential history (``mindlin_liggghts``) and, for epsd / epsd2, its wall spin."""
    t = seed_template()
    lig = seed_body_frames(liggghts_seed(model, case, exe), t)
    tangential = LIGGGHTS_TANGENTIAL if liggghts_terms else "mindlin"
    if liggghts_terms and model in ("epsd", "epsd2"):
        register_wall_spin_models()
        model = model + WALL_SPIN
    jd = jaxdem_seed(model, lig, t, case, tangential)

    def travel(x):
        return float(np.linalg.norm(x[-1, 0, :2] - x[0, 0, :2]))

    return {"liggghts": lig, "jaxdem": jd, "stop_liggghts": travel(lig["x"]), "stop_jaxdem": travel(jd["x"])}


# ---- the study ------------------------------------------------------------------------------------

MODELS = tuple(LIGGGHTS_MODEL)
CASES = ("static", "rolling", "seed")


def _diffs(r: dict, keys=("x", "omega", "tq")) -> dict:
    return {k: relative_difference(r["jaxdem"][k], r["liggghts"][k]) for k in keys if k in r["jaxdem"]}


def summarise_static(model: str, exe: str) -> dict:
    """Per static case: the largest relative torque difference, the final torque magnitude of sphere 1 in both
    codes (N m); for the spring models at the wall also with LIGGGHTS' wall spin fed to jaxdem."""
    out = {}
    for case in (*STATIC_SPINS, "wall"):
        r = static_case(model, case, exe=exe)
        out[case] = {"relative_difference": relative_difference(r["jaxdem"], r["liggghts"]),
                     "torque_liggghts": float(np.linalg.norm(r["liggghts"][-1, 0])),
                     "torque_jaxdem": float(np.linalg.norm(r["jaxdem"][-1, 0]))}
        if case == "wall" and model in ("epsd", "epsd2"):
            w = static_case(model, case, exe=exe, wall_spin=True)
            out[case]["relative_difference_with_wall_spin"] = relative_difference(w["jaxdem"], w["liggghts"])
    return out


def summarise_rolling(model: str, exe: str) -> dict:
    """The rolling sphere as jaxdem runs it and with LIGGGHTS' two extra terms (setup torque, wall spin)."""
    r = rolling_case(model, exe=exe)
    out = {"relative_difference": _diffs(r), "stop_liggghts": r["stop_liggghts"], "stop_jaxdem": r["stop_jaxdem"],
           "stop_analytic": r["stop_analytic"]}
    if model in ("epsd", "epsd2"):
        a = rolling_case(model, exe=exe, same_setup=True, wall_spin=True)
        out.update(relative_difference_liggghts_terms=_diffs(a), stop_jaxdem_liggghts_terms=a["stop_jaxdem"])
    return out


def summarise_seed(model: str, exe: str) -> dict:
    """The seed as jaxdem runs it and with LIGGGHTS' tangential history (and wall spin): stopping distances,
    relative differences before the first contact (the free flight) and over the whole run."""
    out = {}
    for tag, terms in (("", False), ("_liggghts_terms", True)):
        r = seed_case(model, exe=exe, liggghts_terms=terms)
        n = first_contact_frame(r["liggghts"])
        flight = {k: relative_difference(r["jaxdem"][k][:n], r["liggghts"][k][:n]) for k in ("x", "omega")}
        out.update({f"stop_jaxdem{tag}": r["stop_jaxdem"], f"relative_difference{tag}": _diffs(r),
                    f"relative_difference_free_flight{tag}": flight, "stop_liggghts": r["stop_liggghts"],
                    "free_flight_frames": n})
    return out


def summarise(cases, models, exe: str = "liggghts") -> dict:
    fns = {"static": summarise_static, "rolling": summarise_rolling, "seed": summarise_seed}
    return {case: {m: fns[case](m, exe) for m in models} for case in cases}


def _g(v) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def report(s: dict) -> str:
    """The summary as markdown tables."""
    lines = ["# jaxdem's rolling models against LIGGGHTS 3.8, torque by torque (issue #35)", "",
             "Command: `python studies/rolling_twin.py " + " ".join(sys.argv[1:]) + "`; model pairs: "
             + ", ".join(f"jaxdem `{k}` = LIGGGHTS `{v}`" for k, v in LIGGGHTS_MODEL.items()) + ".", ""]
    if "static" in s:
        lines += ["## Static contacts under load, imposed spin (max |jaxdem - LIGGGHTS| / max |LIGGGHTS| over 40 "
                  "steps; final |T| of sphere 1, N m)", "", "| model | case | rel. diff. | |T| LIGGGHTS | "
                  "|T| jaxdem | with LIGGGHTS' wall spin |", "|---|---|---|---|---|---|"]
        for m, cell in s["static"].items():
            for case, c in cell.items():
                lines.append(f"| {m} | {case} | {_g(c['relative_difference'])} | {_g(c['torque_liggghts'])} | "
                             f"{_g(c['torque_jaxdem'])} | {_g(c.get('relative_difference_with_wall_spin', '-'))} |")
        lines.append("")
    if "rolling" in s:
        lines += ["## A sphere rolling to rest (stopping distance, m; rel. diff. of x, omega, torque over all frames)",
                  "", "| model | LIGGGHTS | jaxdem | analytic | rel. diff. x / omega / T | jaxdem with LIGGGHTS' "
                  "terms | rel. diff. with them |", "|---|---|---|---|---|---|---|"]
        for m, c in s["rolling"].items():
            d, a = c["relative_difference"], c.get("relative_difference_liggghts_terms")
            lines.append(f"| {m} | {c['stop_liggghts']:.7g} | {c['stop_jaxdem']:.7g} | {c['stop_analytic']:.7g} | "
                         + " / ".join(_g(d[k]) for k in ("x", "omega", "tq")) + " | "
                         + (f"{c['stop_jaxdem_liggghts_terms']:.7g} | " + " / ".join(_g(a[k]) for k in
                            ("x", "omega", "tq")) if a else "- | -") + " |")
        lines.append("")
    if "seed" in s:
        lines += ["## A nine-sphere seed rolling to rest (horizontal COM travel, m; rel. diff. of x / omega over "
                  "the free flight and over the whole run)", "", "| model | LIGGGHTS | jaxdem | jaxdem with "
                  "LIGGGHTS' terms | free flight | whole run | whole run with LIGGGHTS' terms |",
                  "|---|---|---|---|---|---|---|"]
        for m, c in s["seed"].items():
            f, w, t = (c["relative_difference_free_flight"], c["relative_difference"],
                       c["relative_difference_liggghts_terms"])
            lines.append(f"| {m} | {c['stop_liggghts']:.5g} | {c['stop_jaxdem']:.5g} | "
                         f"{c['stop_jaxdem_liggghts_terms']:.5g} | {_g(f['x'])} / {_g(f['omega'])} | "
                         f"{_g(w['x'])} / {_g(w['omega'])} | {_g(t['x'])} / {_g(t['omega'])} |")
        lines.append("")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES)
    p.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    p.add_argument("--liggghts", default="liggghts")
    p.add_argument("--out", type=Path, default=ROOT / "studies" / "results" / "rolling_twin")
    a = p.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    a.out.mkdir(parents=True, exist_ok=True)
    old = json.loads((a.out / "summary.json").read_text()) if (a.out / "summary.json").exists() else {}
    s = summarise(a.cases, a.models, a.liggghts)
    s = {case: {**old.get(case, {}), **s.get(case, {})} for case in CASES if case in old or case in s}
    (a.out / "summary.json").write_text(json.dumps(s, indent=1))
    text = report(s)
    (a.out / "report.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
