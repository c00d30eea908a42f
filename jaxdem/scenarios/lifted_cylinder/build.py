"""The lifted-cylinder test as a jaxdem batch: packings, walls, per-copy parameters, the simulation and the
phases (settle in the cylinder, lift it clear of the fill, run to rest).

:func:`build_scenario` makes a :class:`LiftedCylinderBatch` (a :class:`~jaxdem.scenarios.base.ProtocolBatch`),
:func:`phase_protocol` its phases; :func:`~jaxdem.scenarios.base.run_protocol` runs them.  Templates and
packings are kept in the one in-process cache of :mod:`jaxdem.simulation` (kinds ``"template"``,
``"packing"``), beside the compiled programs.  JAX is imported inside the functions that simulate: the
parameters, presets and the registry entry stay importable without it (the CLI, Dask workers with fake
simulators).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ...measure.fill import bulk_density, outside_fraction
from ...measure.pile import fill_level
from ..base import Phase, ProtocolBatch, find_unstable
from ..packing import Packing, generate_packing, packing_seeds
from .config import SETTLED_PACKING, ReposeConfig
from .parameters import validate_parameters

__all__ = ["LiftedCylinderBatch", "build_scenario", "phase_protocol", "time_step", "fill_of", "DISCHARGE_STEP"]

#: lift-height step (m) of the discharge curve: from the start of the lift the outside fraction is sampled
#: at least this often (a chunk is run as equal sub-chunks: the same steps, the same state), and the curve
#: is stored at multiples of it
DISCHARGE_STEP = 1e-3
#: the cylinder's index in ``State.wall_offset`` (the plate first: planes before cylinders, WALL_KINDS order)
_CYLINDER_WALL = 1


def _template(cfg: ReposeConfig):
    """The seed template of ``cfg.template`` (``green_onion_seed`` or ``sphere:<radius m>``), cached."""
    from ...physics import shapes
    from ...simulation import cached

    if cfg.template == "green_onion_seed":
        return cached("template", cfg.template, shapes.green_onion_seed)
    if cfg.template.startswith("sphere:"):
        return shapes.sphere(float(cfg.template.split(":", 1)[1]))
    raise ValueError(f"template={cfg.template!r} is not known: allowed 'green_onion_seed' or 'sphere:<radius m>'")


def _new_sim(bodies, dt, domain, cfg: ReposeConfig):
    """A new :class:`~jaxdem.simulation.Simulation` of the batch (its compiled programs come from the one cache
    of :mod:`jaxdem.simulation`, keyed by its Config: equal batches share them).

    Parameters
    ----------
    bodies : Bodies
        The per-copy seeds (leading copy axis).
    dt : float
        Time step (s).
    domain : ((3,), (3,))
        The cell grid's box (m).
    cfg : ReposeConfig
        Skin, dtype and contact model.

    Returns
    -------
    Simulation
        With 'auto' capacities (sized by ``init_state``).
    """
    from ...simulation import CONTACT_SKIN_FRACTION, Simulation

    # skin from the largest sphere the preset allows (not this packing's largest): the same Config,
    # hence the same compiled program, for every packing
    r_max = float(np.max(_template(cfg).radii)) * float(cfg.size_range[1])
    kw = {"skin": cfg.skin_fraction * r_max, "contact_skin": min(CONTACT_SKIN_FRACTION, cfg.skin_fraction) * r_max}
    # every sphere may touch the plate: a wall candidate list of all spheres never overflows
    # (avoids regrowth/recompiles as the pile spreads over the plate)
    kw["wall_capacity"] = int(np.shape(bodies.sphere_radius)[-1])
    sim = Simulation.create(bodies, dt=dt, domain=domain, rolling_model=cfg.rolling_model,
                            rolling_omega_reg=float(cfg.rolling_omega_reg),
                            limit_normal_force=bool(cfg.limit_normal_force), dtype=cfg.dtype, **kw)
    return sim


def _packing(cfg: ReposeConfig, seed: int) -> Packing:
    """The packing of ``cfg`` with random seed ``seed`` (cached: kind ``"packing"``)."""
    from ...simulation import cached

    t = _template(cfg)
    key = (cfg.n_seeds, cfg.cylinder_diameter, cfg.template, cfg.size_sd, tuple(cfg.size_range), seed)
    return cached("packing", key, lambda: generate_packing(
        cfg.n_seeds, t, 0.5 * cfg.cylinder_diameter, seed=seed, size_sd=cfg.size_sd, size_range=cfg.size_range))


def time_step(cfg: ReposeConfig, params: dict, scales=None) -> float:
    """Time step (s): ``cfg.dt_fraction`` of the Rayleigh step of the smallest sphere for the most critical
    parameter set in ``params`` (name -> values; Young's modulus times ``cfg.stiffness_scale``).  The
    smallest sphere is that of the smallest ``scales`` (default: the smallest allowed size factor)."""
    from ...physics.materials import Material, rayleigh_time_step

    p = validate_parameters(params)
    t = _template(cfg)
    smin = float(np.min(scales)) if scales is not None else cfg.size_range[0]
    mat = Material(p["density"], p["youngs_modulus"] * cfg.stiffness_scale, p["poisson_ratio"])
    return float(np.min(rayleigh_time_step(mat, float(t.radii.min()) * smin, cfg.dt_fraction)))


def phase_protocol(cfg: ReposeConfig) -> tuple:
    """The lifted-cylinder test as data: settle in the cylinder, lift it clear of the fill, run to rest.

    Returns
    -------
    tuple of Phase
        settle (``settle_time``, stops at rest), lift (``lift_speed``; duration None: until the rim is
        ``lift_clearance`` above the fill), rest (``rest_time``, stops at rest).
    """
    return (Phase("settle", cfg.settle_time, 0.0, True),
            Phase("lift", None, cfg.lift_speed, False),
            Phase("rest", cfg.rest_time, 0.0, True))


@dataclass
class LiftedCylinderBatch(ProtocolBatch):
    """A batch of lifted-cylinder runs ready to simulate: copy ``b = run * replicates + replicate``.

    Beside the :class:`~jaxdem.scenarios.base.ProtocolBatch` fields: ``cfg``; ``template`` the seed;
    ``bodies`` the per-copy seeds; ``params_by_name`` the validated parameters (name -> (n_runs,));
    ``replicates``; ``copy_seeds`` the packing seed of each copy; ``top`` (m) the top of the tallest
    packing plus a seed; ``col_height`` the cylinder's wall height, ``reach`` the half width of the cell
    grid (m); ``ke_max`` (J, per copy) the blow-up threshold; ``fill`` the settled fill
    (:func:`fill_of`, set when the cylinder starts to move); ``samples`` the discharge record, from the
    moment the cylinder starts to move: ``(phase, step, lift height m, rim height m, outside fraction
    (B,))`` (:func:`jaxdem.measure.fill.outside_fraction`) at the start of the lift and after every
    sub-chunk of the lift and the rest (at most :data:`DISCHARGE_STEP` of lift height apart).  The lift
    height is ``lift_speed x time since the lift began``: the rim's height during the lift, and in the
    rest phase the height the rim would have had it kept rising (it has cleared the fill and touches no
    seed, so the seeds flow out as if it did); the rim height is the cylinder's actual offset.
    """

    cfg: ReposeConfig
    template: object
    bodies: object
    params_by_name: dict
    replicates: int
    copy_seeds: list
    top: float
    col_height: float
    reach: float
    ke_max: np.ndarray
    fill: dict | None = None
    samples: list = field(default_factory=list)

    @property
    def n_runs(self) -> int:
        return len(self.run_ids)

    def estimated_time(self, phases) -> float:
        """Simulated time (s) of the phases, the lift estimated from the packing's top."""
        lift_est = (self.top + self.cfg.lift_clearance) / self.cfg.lift_speed
        return sum(ph.duration if ph.duration is not None else lift_est for ph in phases)

    def start_phase(self, phase: Phase, state) -> tuple:
        """``(duration s, params)``: the fill is measured before the cylinder first moves; the lift lasts
        until the rim is ``lift_clearance`` above it; the cylinder moves at ``phase.cylinder_speed``."""
        if self.fill is None and (phase.cylinder_speed != 0 or phase.duration is None):
            self.fill = fill_of(self, state)
            self.record(state, phase.name)
        if phase.duration is not None:
            duration = phase.duration
        else:
            duration = (float(np.max(self.fill["top"])) + self.cfg.lift_clearance) / phase.cylinder_speed
        return duration, self.params.with_wall_velocity(cylinder=0, velocity=(0.0, 0.0, phase.cylinder_speed))

    def record(self, state, phase: str) -> None:
        """Append the discharge sample of ``state`` to ``samples`` (once per step)."""
        step = int(np.asarray(state.step)[0])
        if self.samples and self.samples[-1][1] == step:
            return
        lift = self.cfg.lift_speed * self.dt * (step - self.samples[0][1]) if self.samples else 0.0
        rim = float(np.asarray(state.wall_offset)[0, _CYLINDER_WALL, 2])
        frac = outside_fraction(np.asarray(state.pos), np.asarray(self.bodies.volume), 0.5 * self.cfg.cylinder_diameter)
        self.samples.append((phase, step, lift, rim, frac))

    def advance(self, state, params, n_steps: int, phase: Phase):
        """One chunk; once the cylinder has moved (lift and rest), the discharge samples after each of the
        equal sub-chunks that keep them at most :data:`DISCHARGE_STEP` of lift height apart.  The sub-chunks
        are the same steps of the same compiled loop, so the state is the one chunk's bit for bit; if a
        capacity overflow regrows the neighbour list inside the chunk (the regrowth repeats a sub-chunk,
        not the chunk), the chunk is run again as one and only its end is sampled, so the physics stays
        that of the default :meth:`ProtocolBatch.advance`."""
        if self.fill is None:  # settling inside the cylinder: nothing leaves it
            return super().advance(state, params, n_steps, phase)
        pieces = math.ceil(n_steps * self.cfg.lift_speed * self.dt / DISCHARGE_STEP - 1e-9)
        if pieces <= 1:
            new = super().advance(state, params, n_steps, phase)
            self.record(new, phase.name)
            return new
        cfg0, n0 = self.sim.config, len(self.samples)
        new = self.sim.run(state, params, n_steps=n_steps, chunk=math.ceil(n_steps / pieces),
                           callback=lambda s: self.record(s, phase.name))
        if self.sim.config != cfg0:
            del self.samples[n0:]
            self.sim.config = cfg0
            new = super().advance(state, params, n_steps, phase)
            self.record(new, phase.name)
        return new

    def check(self, state, params, phase: str) -> np.ndarray:
        """Kinetic energy (B,) J; raises SimulationUnstable on NaN, seeds through the plate or flying off
        (20 grid half-widths), or a kinetic energy above ``ke_max``."""
        pos = np.asarray(state.pos)
        ke = self.sim.kinetic_energy(state, params) if np.isfinite(pos).all() else None
        b, reason = find_unstable(pos, ke, ke_max=self.ke_max, z_range=(-2e-3, self.col_height + 0.1),
                                  reach=20 * self.reach)
        if b is not None:
            raise self.unstable(state, b, f"{reason} in the {phase} phase")
        return ke


def _batched_bodies(template, pack_of, copy_seeds):
    """One :class:`~jaxdem.physics.state.Bodies` with a leading copy axis (packings differ in their size scales)."""
    from ...physics.state import Bodies

    body_of = {s: Bodies.from_templates(template, pack_of[s].scales) for s in sorted(set(copy_seeds))}
    bods = [body_of[s] for s in copy_seeds]
    return Bodies(
        sphere_body=bods[0].sphere_body,
        sphere_offset=np.stack([b.sphere_offset for b in bods]),
        sphere_radius=np.stack([b.sphere_radius for b in bods]),
        volume=np.stack([b.volume for b in bods]),
        inertia=np.stack([b.inertia for b in bods]),
    )


def _grid_domain(cfg, bodies, top):
    """Wall height of the cylinder and the cell-grid box: the cylinder, or the base of a 15-degree cone
    of the loose bulk volume, whichever is wider.  Both follow the preset, not the packing (the wall
    height is rounded up to 5 mm, the bulk is that of seeds of nominal size), so batches of other
    packings get the same grid and share the compiled program."""
    col_height = max(math.ceil((top + 5e-3) / 5e-3) * 5e-3, cfg.generation_height)
    bulk = cfg.n_seeds * float(_template(cfg).volume) / SETTLED_PACKING
    reach = 1.3 * max(0.5 * cfg.cylinder_diameter,
                      (3.0 * bulk / (math.pi * math.tan(math.radians(15.0)))) ** (1.0 / 3.0)) + 5e-3
    return col_height, reach, ((-reach, -reach, -2e-3), (reach, reach, col_height + 5e-3))


def build_scenario(cfg: ReposeConfig, params: dict | None = None, *, replicates: int = 1, seed: int = 0,
                   dt: float | None = None, run_ids=None, packing: str = "shared") -> LiftedCylinderBatch:
    """Packings, seeds, walls, per-copy parameters and the simulation of a batch.

    Parameters
    ----------
    cfg : ReposeConfig
        The static configuration.
    params : dict or None
        Name -> scalar or (n_runs,) array (SI units; missing names: the defaults).
    replicates, seed, dt, run_ids, packing
        As :func:`jaxdem.scenarios.lifted_cylinder.simulate_repose`.

    Returns
    -------
    LiftedCylinderBatch
        Copy ``b = run * replicates + replicate``, ready for :func:`~jaxdem.scenarios.base.run_protocol`.
    """
    from ...physics.materials import Material
    from ...physics.walls import make_walls
    from ...simulation import Params

    if int(replicates) < 1:
        raise ValueError(f"replicates={replicates!r} is out of range: allowed >= 1")
    R = int(replicates)
    p = validate_parameters(params or {})
    n_runs = len(next(iter(p.values())))
    run_ids = np.arange(n_runs) if run_ids is None else np.asarray(run_ids)
    if run_ids.shape != (n_runs,):
        raise ValueError(f"run_ids has shape {run_ids.shape}; expected ({n_runs},)")
    B = n_runs * R
    copy_run = np.repeat(np.arange(n_runs), R)
    copy_seeds = packing_seeds(run_ids, R, seed=seed, packing=packing)
    pack_of = {s: _packing(cfg, s) for s in sorted(set(copy_seeds))}
    packs = [pack_of[s] for s in copy_seeds]
    t = _template(cfg)
    dt = float(time_step(cfg, p) if dt is None else dt)  # smallest allowed seed size: one dt for every packing
    bodies = _batched_bodies(t, pack_of, copy_seeds)
    D = cfg.cylinder_diameter
    top = max(pk.height for pk in packs) + 2 * t.bounding_radius * cfg.size_range[1]
    col_height, reach, domain = _grid_domain(cfg, bodies, top)
    walls = make_walls(planes=[dict(point=(0, 0, 0), normal=(0, 0, 1))],
                       cylinders=[dict(center=(0, 0, 0), radius=0.5 * D, height=col_height + 0.05)])
    pc = {k: v[copy_run] for k, v in p.items()}
    params_b = Params.create(
        density=pc["density"], youngs_modulus=pc["youngs_modulus"] * cfg.stiffness_scale,
        poisson_ratio=pc["poisson_ratio"], restitution_pp=pc["restitution_pp"], friction_pp=pc["friction_pp"],
        rolling_friction_pp=pc["rolling_friction_pp"], restitution_pw=pc["restitution_pw"],
        friction_pw=pc["friction_pw"], rolling_friction_pw=pc["rolling_friction_pw"],
        walls=walls, wall_material=Material.steel())
    # a new Simulation per batch; its compiled programs come from the one cache of jaxdem.simulation,
    # keyed by its Config (shapes, dt, grid, capacities sized from the packing, contact model)
    sim = _new_sim(bodies, dt, domain, cfg)
    state = sim.init_state(params_b, np.stack([pk.positions for pk in packs]),
                           quaternions=np.stack([pk.quaternions for pk in packs]), batch=B)
    m_tot = (pc["density"][:, None] * np.asarray(bodies.volume)).sum(1)  # (B,) kg
    return LiftedCylinderBatch(
        sim=sim, state=state, params=params_b, dt=dt, chunk_steps=cfg.chunk_steps, run_ids=run_ids,
        copy_run=copy_run, ke_rest=0.5 * m_tot * cfg.rest_speed**2, label=f"{cfg.name} x{B}", cfg=cfg, template=t,
        bodies=bodies, params_by_name=p, replicates=R, copy_seeds=copy_seeds, top=top, col_height=col_height,
        reach=reach, ke_max=10.0 * m_tot * 9.81 * col_height + 1e-12)  # more than all the potential energy


def fill_of(scn: "LiftedCylinderBatch", state) -> dict:
    """The settled fill inside the cylinder, per copy (B,): ``top`` (m) the top of the highest seed,
    ``level`` (m) its levelled top (:func:`jaxdem.measure.pile.fill_level`, columns one seed bounding radius
    wide: the height a lab reads after levelling the cup), ``mass`` (kg) the seed mass (density x the
    seeds' volumes) and ``bulk_density`` (kg m-3) ``mass / (pi D^2 / 4 x level)``
    (:func:`jaxdem.measure.fill.bulk_density`; the levelled top, not the highest seed, so that one seed
    standing proud does not lower it)."""
    xs = np.asarray(scn.sim.sphere_positions(state))
    rad = np.broadcast_to(np.asarray(scn.bodies.sphere_radius), xs.shape[:2])
    level = np.array([fill_level(xs[b], rad[b], container_radius=0.5 * scn.cfg.cylinder_diameter,
                                 cell=float(scn.template.bounding_radius)) for b in range(xs.shape[0])])
    mass = scn.params_by_name["density"][scn.copy_run] * np.asarray(scn.bodies.volume, float).sum(-1)
    return {"top": np.max(xs[..., 2] + rad, axis=1), "level": level, "mass": mass,
            "bulk_density": bulk_density(mass, scn.cfg.cylinder_diameter, level)}
