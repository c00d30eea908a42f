"""The lifted-cylinder repose-angle test (Tao et al. 2023), batched over parameter sets and replicates.

Scenario: seeds are generated inside a steel cylinder standing on a steel plate (random orientations,
per-seed size from a truncated normal, no overlaps), settle under gravity, the cylinder is lifted at
``lift_speed`` (0.1 m/s) until its bottom edge clears the pile, and the seeds run until at rest (kinetic
energy criterion, with a maximum time).  The final pile's repose angle is measured two independent ways
(:mod:`jaxdem.measure`): geometrically from surface profiles in vertical slices, and from rendered side
silhouettes measured by the photo routine (:mod:`jaxdem.imaging`).

One call of :func:`simulate_repose` runs a whole batch of parameter sets times replicates together
(one compiled program, a leading batch axis).  Replicate ``r`` uses the same random packing for every
parameter set (common random numbers), seeded by ``seed + r``.

Parameters (the same names in the API, ``demcal simulate --set``, designs and datasets; SI units):

=====================  ========  ===========================================  =============
name                   paper     meaning                                      default
=====================  ========  ===========================================  =============
poisson_ratio          S1        Poisson's ratio of the seed                  0.481 (measured)
density                S2        seed density, kg/m^3                         1085 (measured)
youngs_modulus         S3        seed Young's modulus, Pa                     29.8e6 (measured)
restitution_pp         S4        restitution seed-seed                        0.125
friction_pw            S5        static friction seed-steel                   0.310
friction_pp            S6        static friction seed-seed                    0.424
rolling_friction_pp    S7        rolling friction seed-seed                   0.085
restitution_pw         S8        restitution seed-steel                       0.39
rolling_friction_pw    S9        rolling friction seed-steel                  0.125
=====================  ========  ===========================================  =============

Defaults: the measured material values, the paper's calibrated optimum for S5-S7, and the centre point
of the paper's Plackett-Burman design (Table 2, rows 2/8/14) for the other contact parameters.  The
steel is :meth:`jaxdem.physics.materials.Material.steel`.  Note the paper's Table 1 gives Young's modulus in MPa;
here it is in Pa.
"""
from __future__ import annotations

import dataclasses
import json
import math
import platform
import time
from dataclasses import dataclass

import numpy as np
import xarray as xr

from .presets import SETTLED_PACKING, ReposeConfig, get_preset

__all__ = [
    "PARAMETERS",
    "PAPER_SYMBOLS",
    "DEFAULTS",
    "parameter_table",
    "validate_parameters",
    "Packing",
    "generate_packing",
    "simulate_repose",
    "Phase",
    "phase_protocol",
    "Scenario",
    "build_scenario",
    "run_protocol",
    "remeasure_repose",
    "packing_seeds",
    "run_repose_campaign",
    "find_unstable",
    "time_step",
]


@dataclass(frozen=True)
class Parameter:
    name: str
    symbol: str
    units: str
    default: float
    low: float  # allowed range (inclusive low unless open_low)
    high: float
    open_low: bool
    open_high: bool
    description: str


PARAMETERS = {
    p.name: p
    for p in [
        Parameter("poisson_ratio", "S1", "1", 0.481, -1.0, 0.5, True, True, "Poisson's ratio of the seed"),
        Parameter("density", "S2", "kg m-3", 1085.0, 0.0, math.inf, True, True, "seed density"),
        Parameter("youngs_modulus", "S3", "Pa", 29.8e6, 0.0, math.inf, True, True, "seed Young's modulus"),
        Parameter("restitution_pp", "S4", "1", 0.125, 0.0, 1.0, True, False, "restitution seed-seed"),
        Parameter("friction_pw", "S5", "1", 0.310, 0.0, math.inf, False, True, "static friction seed-steel"),
        Parameter("friction_pp", "S6", "1", 0.424, 0.0, math.inf, False, True, "static friction seed-seed"),
        Parameter("rolling_friction_pp", "S7", "1", 0.085, 0.0, math.inf, False, True, "rolling friction seed-seed"),
        Parameter("restitution_pw", "S8", "1", 0.39, 0.0, 1.0, True, False, "restitution seed-steel"),
        Parameter("rolling_friction_pw", "S9", "1", 0.125, 0.0, math.inf, False, True, "rolling friction seed-steel"),
    ]
}
PAPER_SYMBOLS = {p.symbol: p.name for p in PARAMETERS.values()}
DEFAULTS = {p.name: p.default for p in PARAMETERS.values()}


def parameter_table():
    """The parameters as a pandas DataFrame (name, paper symbol, units, default, allowed range)."""
    import pandas as pd

    rows = []
    for p in PARAMETERS.values():
        lo = ("(" if p.open_low else "[") + f"{p.low:g}"
        hi = f"{p.high:g}" + (")" if p.open_high else "]")
        rows.append(dict(name=p.name, symbol=p.symbol, units=p.units, default=p.default,
                         allowed=f"{lo}, {hi}", description=p.description))
    return pd.DataFrame(rows).set_index("name")


def validate_parameters(params: dict) -> dict:
    """Complete ``params`` (name -> scalar or 1-D array over runs) with defaults and check ranges.

    Returns name -> float64 array of shape (n_runs,).  Unknown names, mismatched lengths and out-of-range
    values raise ``ValueError`` naming the parameter, the value and the allowed range.
    """
    bad = [k for k in params if k not in PARAMETERS]
    if bad:
        raise ValueError(f"unknown parameter(s) {bad}; allowed: {list(PARAMETERS)}")
    arrays = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in params.items()}
    n = max([a.size for a in arrays.values()] + [1])
    out = {}
    for name, p in PARAMETERS.items():
        a = arrays.get(name, np.array([p.default]))
        if a.ndim != 1 or a.size not in (1, n):
            raise ValueError(f"{name} has {a.size} values but the batch has {n} runs")
        a = np.broadcast_to(a, (n,)).astype(float).copy()
        ok = np.isfinite(a)
        ok &= (a > p.low) if p.open_low else (a >= p.low)
        ok &= (a < p.high) if p.open_high else (a <= p.high)
        if not ok.all():
            lo = ("(" if p.open_low else "[") + f"{p.low:g}"
            hi = f"{p.high:g}" + (")" if p.open_high else "]")
            raise ValueError(f"{name}={float(a[~ok][0])!r} is out of range: allowed {lo}, {hi}")
        out[name] = a
    return out


# ---------------------------------------------------------------------------------------------------
# packing generation (numpy, seeded)
# ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Packing:
    """Initial seeds: ``positions`` (n, 3) m (centres of mass), ``quaternions`` (n, 4) scalar-first
    (w, x, y, z) body-to-world, ``scales`` (n,) size factors, ``seed`` the random seed used."""

    positions: np.ndarray
    quaternions: np.ndarray
    scales: np.ndarray
    seed: int

    @property
    def height(self) -> float:
        return float(self.positions[:, 2].max())


def _random_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q * np.sign(q[:, :1] + 1e-300)


def sphere_positions(template_offsets, positions, quaternions, scales):
    """World positions (n, k, 3) of the sub-spheres of seeds (template offsets (k, 3) in the body frame),
    numpy float64 (the physics' :func:`~jaxdem.physics.integrate.rotate`)."""
    from .physics.integrate import rotate

    off = np.asarray(template_offsets, dtype=float)[None] * np.asarray(scales, dtype=float)[:, None, None]
    q = np.asarray(quaternions, dtype=float)[:, None, :]
    return np.asarray(positions, dtype=float)[:, None, :] + rotate(q, off, xp=np)


def _lowest_free(world, com, ok, ri, bound, placed_c, placed_r, rmax):
    """Index of the lowest candidate (by COM height) among ``ok`` whose spheres ``world`` (K, k, 3) of
    radii ``ri`` overlap no placed sphere, or None.  Candidates are tested lowest first, each against the
    placed spheres within reach of its centre ``com`` (bounding radius ``bound`` + 2 ``rmax``) only: the
    same choice as testing all candidates and taking the lowest free one, with far fewer distances."""
    order = np.nonzero(ok)[0]
    order = order[np.argsort(com[order, 2], kind="stable")]
    reach2 = (bound + 2 * rmax) ** 2
    for j in order:
        d = placed_c - com[j]
        near = (d[:, 0] ** 2 + d[:, 1] ** 2 + d[:, 2] ** 2) < reach2
        if not near.any():
            return int(j)
        pc, pr = placed_c[near], placed_r[near]
        d2 = np.sum((world[j][:, None, :] - pc[None]) ** 2, axis=-1)
        if (d2 >= (ri[:, None] + pr[None, :]) ** 2).all():
            return int(j)
    return None


def generate_packing(
    n_seeds: int,
    template,
    cylinder_radius: float,
    *,
    seed: int = 0,
    size_sd: float = 0.05,
    size_range=(0.85, 1.15),
    gap: float = 0.02,
    candidates: int = 96,
) -> Packing:
    """Seeds placed one by one without overlaps inside a cylinder of ``cylinder_radius`` (m) on z = 0.

    Each seed gets a random orientation and a size scale (truncated normal, relative s.d. ``size_sd``);
    of ``candidates`` random positions in a band around the current fill level, the lowest one that
    overlaps neither placed seeds nor the walls (with a clearance of ``gap`` times the sphere radius)
    is taken; the level rises when no candidate fits.  This gives a loose random packing somewhat
    taller than the settled one (the settling phase compacts it).
    ``template`` has ``offsets`` (k, 3) and ``radii`` (k,) (m).
    """
    from .physics.integrate import quat_to_matrix

    rng = np.random.default_rng(seed)
    off = np.asarray(template.offsets, dtype=float)
    rad = np.asarray(template.radii, dtype=float)
    if size_sd > 0:
        from scipy.stats import truncnorm

        lo, hi = size_range
        a, b = (lo - 1) / size_sd, (hi - 1) / size_sd
        scales = truncnorm.rvs(a, b, loc=1.0, scale=size_sd, size=n_seeds, random_state=rng)
    else:
        scales = np.ones(n_seeds)
    bound = float((np.linalg.norm(off, axis=1) + rad).max())
    if cylinder_radius < 1.05 * bound * max(scales.max(), 1.0):
        raise ValueError(
            f"cylinder_radius={cylinder_radius!r} m is too small for a seed of bounding radius {bound:.3g} m"
        )
    placed_c = np.zeros((0, 3))
    placed_r = np.zeros(0)
    pos = np.zeros((n_seeds, 3))
    quat = np.zeros((n_seeds, 4))
    level = 0.0
    rmax = float(rad.max() * scales.max() * (1 + gap))
    for i in range(n_seeds):
        s = scales[i]
        ri = rad * s * (1 + gap)
        b_i = bound * s
        tries = 0
        while True:
            q = _random_quaternions(rng, candidates)
            R = quat_to_matrix(q, xp=np)
            sub = np.einsum("nij,kj->nki", R, off * s)  # (K, k, 3) relative
            rr = (cylinder_radius - b_i) * np.sqrt(rng.uniform(0, 1, candidates))
            th = rng.uniform(0, 2 * np.pi, candidates)
            z = rng.uniform(max(0.0, level - 3.0 * b_i), level + b_i, candidates)
            c = np.c_[rr * np.cos(th), rr * np.sin(th), z]
            world = c[:, None, :] + sub
            ok = (world[..., 2] - ri[None] >= 0).all(1)
            ok &= (np.hypot(world[..., 0], world[..., 1]) + ri[None] <= cylinder_radius).all(1)
            j = _lowest_free(world, c, ok, ri, b_i, placed_c, placed_r, rmax)
            if j is not None:
                pos[i], quat[i] = c[j], q[j]
                placed_c = np.vstack([placed_c, world[j]])
                placed_r = np.concatenate([placed_r, ri])
                break
            tries += 1
            if tries % 3 == 0:
                level += 0.25 * b_i
            if tries > 400:
                raise RuntimeError(f"could not place seed {i} of {n_seeds}: packing generation failed")
    return Packing(pos, quat, scales, int(seed))


# ---------------------------------------------------------------------------------------------------
# the batched lifted-cylinder simulation
# ---------------------------------------------------------------------------------------------------

_SIM_CACHE: dict = {}


def find_unstable(pos, ke=None, *, ke_max=None, z_range=(-np.inf, np.inf), reach=np.inf):
    """First unstable copy of a batch and why, or ``(None, None)``.

    ``pos`` (B, N, 3) body centres (m); ``ke`` (B,) kinetic energies (J) or None; a copy is unstable
    when it has a NaN/inf position, a seed below/above ``z_range`` (fell through the plate, flew off)
    or further than ``reach`` (m) from the axis, or a kinetic energy that is not finite or above
    ``ke_max`` (J; more than the potential energy the seeds started with: an energy blow-up).
    """
    pos = np.asarray(pos)
    bad = ~np.isfinite(pos).all(axis=(1, 2))
    if bad.any():
        return int(np.argmax(bad)), "NaN/inf in the seed positions"
    z = pos[..., 2]
    bad = ((z < z_range[0]) | (z > z_range[1]) | (np.hypot(pos[..., 0], pos[..., 1]) > reach)).any(1)
    if bad.any():
        return int(np.argmax(bad)), "seeds left the domain (through the plate or flying away)"
    if ke is not None:
        ke = np.asarray(ke, float)
        bad = ~np.isfinite(ke) | ((ke > ke_max) if ke_max is not None else False)
        if np.any(bad):
            return int(np.argmax(bad)), f"kinetic energy blew up ({float(ke[np.argmax(bad)]):.3g} J)"
    return None, None


def _template(cfg: ReposeConfig):
    from .physics import shapes

    if cfg.template == "green_onion_seed":
        return _cached(("template", cfg.template), shapes.green_onion_seed)
    if cfg.template.startswith("sphere:"):
        return shapes.sphere(float(cfg.template.split(":", 1)[1]))
    raise ValueError(f"template={cfg.template!r} is not known: allowed 'green_onion_seed' or 'sphere:<radius m>'")


def _cached(key, make, keep: int = 6):
    """Module cache (templates, packings, compiled simulations); at most ``keep`` simulations are kept."""
    if key not in _SIM_CACHE:
        if key[0] == "sim":
            sims = [k for k in _SIM_CACHE if k[0] == "sim"]
            for k in sims[: max(len(sims) - keep + 1, 0)]:
                del _SIM_CACHE[k]
        _SIM_CACHE[key] = make()
    return _SIM_CACHE[key]


def _new_sim(Simulation, bodies, dt, domain, cfg: ReposeConfig):
    # skin from the largest sphere the preset allows (not this packing's largest): the same Config,
    # hence the same compiled program, for every packing
    r_max = float(np.max(_template(cfg).radii)) * float(cfg.size_range[1])
    from .simulation import CONTACT_SKIN_FRACTION

    kw = {"skin": cfg.skin_fraction * r_max, "contact_skin": min(CONTACT_SKIN_FRACTION, cfg.skin_fraction) * r_max}
    import dataclasses

    from .simulation import Config

    if "wall_capacity" in {f.name for f in dataclasses.fields(Config)}:
        # every sphere may touch the plate: a wall candidate list of all spheres never overflows
        # (avoids regrowth/recompiles as the pile spreads over the plate)
        kw["wall_capacity"] = int(np.shape(bodies.sphere_radius)[-1])
    sim = Simulation.create(bodies, dt=dt, domain=domain, rolling_model=cfg.rolling_model,
                            limit_normal_force=bool(cfg.limit_normal_force), dtype=cfg.dtype, **kw)
    return sim, sim.config


def _packing(cfg: ReposeConfig, seed: int) -> Packing:
    t = _template(cfg)
    key = ("packing", cfg.n_seeds, cfg.cylinder_diameter, cfg.template, cfg.size_sd, tuple(cfg.size_range), seed)
    return _cached(key, lambda: generate_packing(
        cfg.n_seeds, t, 0.5 * cfg.cylinder_diameter, seed=seed, size_sd=cfg.size_sd, size_range=cfg.size_range))


def time_step(cfg: ReposeConfig, params: dict, scales=None) -> float:
    """Time step (s): ``cfg.dt_fraction`` of the Rayleigh step of the smallest sphere for the most critical
    parameter set in ``params`` (name -> values; Young's modulus times ``cfg.stiffness_scale``).  The
    smallest sphere is that of the smallest ``scales`` (default: the smallest allowed size factor)."""
    from .physics.materials import Material, rayleigh_time_step

    p = validate_parameters(params)
    t = _template(cfg)
    smin = float(np.min(scales)) if scales is not None else cfg.size_range[0]
    mat = Material(p["density"], p["youngs_modulus"] * cfg.stiffness_scale, p["poisson_ratio"])
    return float(np.min(rayleigh_time_step(mat, float(t.radii.min()) * smin, cfg.dt_fraction)))


def _versions() -> dict:
    import jax

    import jaxdem

    v = {"jaxdem": getattr(jaxdem, "__version__", "?"), "jax": jax.__version__, "numpy": np.__version__,
         "xarray": xr.__version__, "python": platform.python_version()}
    try:
        v["device"] = str(jax.devices()[0])
    except Exception:  # pragma: no cover
        v["device"] = "?"
    return v


class _Bar:
    """Progress: simulated time of the batch with tqdm (or a callable taking status text, or nothing)."""

    def __init__(self, progress, total_time, n_copies, label):
        self.cb = progress if callable(progress) else None
        self.bar = None
        self.label = label
        if progress is True:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=round(total_time, 4), unit="s(sim)", desc=label, dynamic_ncols=True,
                            bar_format="{desc}: {n:.3f}/{total:.3f} s simulated |{bar}| {elapsed}<{remaining} "
                                       "{postfix}")
        self.t = 0.0

    def update(self, t, phase):
        text = f"{phase} t={t:.3f} s"
        if self.bar is not None:
            self.bar.n = min(round(t, 4), self.bar.total)
            self.bar.set_postfix_str(phase, refresh=True)
        if self.cb is not None:
            self.cb(f"{self.label}: {text}")

    def close(self, status: str = "stopped"):
        """End the bar with ``status`` ("done": at the simulated time reached, the total being an estimate).

        tqdm's close draws the bar once more; the last update has already drawn it, so the final line is
        changed first (without drawing), else it would be printed twice.
        """
        if self.bar is not None:
            if status == "done":
                self.bar.total = self.bar.n
            self.bar.set_postfix_str(status, refresh=False)
            self.bar.close()


def packing_seeds(run_ids, replicates: int, *, seed: int = 0, packing: str = "shared") -> list:
    """Random seed of the initial packing of every copy (run i, replicate r) -> index ``i * R + r``.

    ``"shared"``: ``seed + r`` (every run uses the same R packings: common random numbers);
    ``"per_run"``: ``seed + 1000 * run_id + r`` (independent packings that do not depend on batching).
    """
    R = int(replicates)
    run_ids = np.atleast_1d(np.asarray(run_ids))
    if packing == "shared":
        return [int(seed) + r for _ in range(run_ids.size) for r in range(R)]
    if packing == "per_run":
        if R > 1000:
            raise ValueError(f"replicates={R} is out of range for packing='per_run': allowed <= 1000")
        if not np.issubdtype(run_ids.dtype, np.integer) or (run_ids < 0).any():
            raise ValueError(f"packing='per_run' needs non-negative integer run ids, got {run_ids.tolist()[:5]}")
        return [int(seed) + 1000 * int(i) + r for i in run_ids for r in range(R)]
    raise ValueError(f"packing={packing!r} is not known: allowed 'shared' or 'per_run'")


def _measure_piles(xs, rad, cfg: ReposeConfig, n_runs: int, R: int, measure_image: bool = True) -> dict:
    """Geometric, image and silhouette repose angles (:func:`jaxdem.measure.pile_angles`) of the final
    piles ``xs`` (B, S, 3), ``rad`` (B, S) (m); copy b = run * R + replicate.  Returns name -> (n_runs, R)
    arrays (NaN where a pile is too flat)."""
    from .measure import PILE_ANGLE_NAMES, pile_angles

    res = {k: np.full((n_runs, R), np.nan) for k in PILE_ANGLE_NAMES}
    for b in range(n_runs * R):
        i, r = divmod(b, R)
        one = pile_angles(xs[b], rad[b], center=(0.0, 0.0), plate_radius=cfg.plate_extent, n_slices=cfg.n_slices,
                          slice_width=cfg.slice_width, n_views=cfg.n_views, measure_image=measure_image)
        for k, v in one.items():
            res[k][i, r] = v
    return res


def remeasure_repose(ds: xr.Dataset, *, measure_image: bool = True, **config_changes) -> xr.Dataset:
    """Measure the stored final piles of a :func:`simulate_repose` Dataset again (e.g. after a change of
    the measurement or with other ``n_slices``/``slice_width``/``n_views``); returns a copy with the
    angle variables replaced.  Needs ``final_sphere_position`` (``store_positions=True``)."""
    if "final_sphere_position" not in ds:
        raise ValueError("the dataset has no final_sphere_position: it was simulated with store_positions=False")
    stored = json.loads(ds.attrs["config"])
    cfg = ReposeConfig(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in stored.items()})
    if config_changes:
        cfg = cfg.replace(**config_changes)
    n_runs, R = ds.sizes["run"], ds.sizes["replicate"]
    xs = ds["final_sphere_position"].values.astype(float).reshape(n_runs * R, -1, 3)
    rad = ds["sphere_radius"].values.astype(float).reshape(n_runs * R, -1)
    res = _measure_piles(xs, rad, cfg, n_runs, R, measure_image)
    out = ds.copy()
    for k, v in res.items():
        out[k] = (("run", "replicate"), v, out[k].attrs if k in out else {"units": "degree"})
    out.attrs["measurement"] = json.dumps({"n_slices": cfg.n_slices, "slice_width": cfg.slice_width,
                                           "n_views": cfg.n_views, "remeasured": True})
    return out



@dataclass(frozen=True)
class Phase:
    """One phase of the lifted-cylinder protocol.

    ``name`` (settle, lift, rest); ``duration`` its maximum length (s), or None for the lift: until the
    cylinder's bottom rim is ``lift_clearance`` above the top of the settled fill; ``cylinder_speed``
    (m/s, upwards) of the cylinder during it; ``stop_at_rest``: end early when every copy is at rest.
    """

    name: str
    duration: float | None
    cylinder_speed: float
    stop_at_rest: bool


def phase_protocol(cfg: ReposeConfig) -> tuple:
    """The lifted-cylinder test as data: settle in the cylinder, lift it clear of the fill, run to rest."""
    return (Phase("settle", cfg.settle_time, 0.0, True),
            Phase("lift", None, cfg.lift_speed, False),
            Phase("rest", cfg.rest_time, 0.0, True))


@dataclass
class Scenario:
    """A batch of lifted-cylinder runs ready to simulate: copy ``b = run * replicates + replicate``.

    ``sim`` the (cached, compiled) :class:`~jaxdem.simulation.Simulation`, ``state`` its initial state,
    ``params`` the per-copy contact parameters, ``bodies`` the per-copy seeds; ``copy_run`` the run
    index of each copy, ``copy_seeds`` its packing seed; ``col_height`` the cylinder's wall height,
    ``reach`` the half width of the cell grid (m); ``ke_rest``/``ke_max`` (J, per copy) the at-rest and
    blow-up thresholds; ``params_by_name`` the validated parameters (name -> (n_runs,)).
    """

    cfg: ReposeConfig
    template: object
    sim: object
    state: object
    params: object
    bodies: object
    params_by_name: dict
    run_ids: np.ndarray
    replicates: int
    copy_run: np.ndarray
    copy_seeds: list
    dt: float
    top: float
    col_height: float
    reach: float
    ke_rest: np.ndarray
    ke_max: np.ndarray

    @property
    def n_runs(self) -> int:
        return len(self.run_ids)


def _batched_bodies(template, pack_of, copy_seeds):
    """One :class:`~jaxdem.physics.state.Bodies` with a leading copy axis (packings differ in their size scales)."""
    from .physics.state import Bodies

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
                   dt: float | None = None, run_ids=None, packing: str = "shared") -> Scenario:
    """Packings, seeds, walls, per-copy parameters and the compiled simulation of a batch (see
    :func:`simulate_repose` for the arguments)."""
    from .physics.materials import Material
    from .simulation import Params, Simulation
    from .physics.walls import make_walls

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
    # the compiled program depends on shapes, dt, the grid and the contact model (not on the phase times)
    key = ("sim", cfg.n_seeds, D, cfg.template, cfg.size_sd, tuple(cfg.size_range), cfg.dtype, B,
           tuple(copy_seeds), round(dt, 15), domain, cfg.skin_fraction, cfg.rolling_model, cfg.limit_normal_force)
    sim, config0 = _cached(key, lambda: _new_sim(Simulation, bodies, dt, domain, cfg))
    # start from the initial capacities (a run may have regrown them): same program, same trajectory
    sim.config = config0
    state = sim.init_state(params_b, np.stack([pk.positions for pk in packs]),
                           quaternions=np.stack([pk.quaternions for pk in packs]), batch=B)
    m_tot = (pc["density"][:, None] * np.asarray(bodies.volume)).sum(1)  # (B,) kg
    return Scenario(cfg=cfg, template=t, sim=sim, state=state, params=params_b, bodies=bodies, params_by_name=p,
                    run_ids=run_ids, replicates=R, copy_run=copy_run, copy_seeds=copy_seeds, dt=dt, top=top,
                    col_height=col_height, reach=reach, ke_rest=0.5 * m_tot * cfg.rest_speed**2,
                    ke_max=10.0 * m_tot * 9.81 * col_height + 1e-12)  # more than all the potential energy


def _fill(scn: Scenario, state) -> dict:
    """The settled fill inside the cylinder, per copy (B,) m: ``top``, the top of the highest seed, and
    ``level``, its levelled top (:func:`jaxdem.measure.fill_level`, columns one seed bounding radius wide:
    the height a lab reads after levelling the cup)."""
    from .measure import fill_level

    xs = np.asarray(scn.sim.sphere_positions(state))
    rad = np.broadcast_to(np.asarray(scn.bodies.sphere_radius), xs.shape[:2])
    level = [fill_level(xs[b], rad[b], container_radius=0.5 * scn.cfg.cylinder_diameter,
                        cell=float(scn.template.bounding_radius)) for b in range(xs.shape[0])]
    return {"top": np.max(xs[..., 2] + rad, axis=1), "level": np.array(level)}


def run_protocol(scn: Scenario, phases, progress=True):
    """Run the ``phases`` (:func:`phase_protocol`) on the scenario; check stability every chunk.

    Returns ``(state, ke, end_times, fill)``: final state, final kinetic energy (B,) J, the simulated
    time at the end of each phase (name -> s) and the fill before the first moving-cylinder phase:
    ``{"top": (B,) m, "level": (B,) m}`` (:func:`_fill`).
    Raises :class:`jaxdem.campaign.SimulationUnstable` naming the run, the step and the phase.
    """
    from .campaign import SimulationUnstable

    cfg, sim = scn.cfg, scn.sim
    lift_est = (scn.top + cfg.lift_clearance) / cfg.lift_speed
    total = sum(ph.duration if ph.duration is not None else lift_est for ph in phases)
    bar = _Bar(progress, total, len(scn.copy_run), f"{cfg.name} x{len(scn.copy_run)}")

    def check(state, params_b, phase):
        pos = np.asarray(state.pos)
        step = int(np.asarray(state.step)[0])
        tsim = float(np.asarray(state.time)[0])
        ke = sim.kinetic_energy(state, params_b) if np.isfinite(pos).all() else None
        b, reason = find_unstable(pos, ke, ke_max=scn.ke_max, z_range=(-2e-3, scn.col_height + 0.1),
                                  reach=20 * scn.reach)
        if b is not None:
            raise SimulationUnstable(f"{reason} in the {phase} phase", run=int(scn.run_ids[scn.copy_run[b]]),
                                     step=step, time=tsim)
        bar.update(tsim, phase)
        return ke

    state, ke, ends, fill = scn.state, None, {}, None
    try:
        for ph in phases:
            if fill is None and (ph.cylinder_speed != 0 or ph.duration is None):
                fill = _fill(scn, state)
            if ph.duration is not None:
                duration = ph.duration
            else:
                duration = (float(np.max(fill["top"])) + cfg.lift_clearance) / ph.cylinder_speed
            params_b = scn.params.with_wall_velocity(cylinder=0, velocity=(0.0, 0.0, ph.cylinder_speed))
            n_total, done = int(math.ceil(duration / scn.dt)), 0
            while done < n_total:
                k = min(cfg.chunk_steps, n_total - done)
                state = sim.run(state, params_b, n_steps=k, chunk=k)
                done += k
                ke = check(state, params_b, ph.name)
                if ph.stop_at_rest and np.all(ke < scn.ke_rest):
                    break
            ends[ph.name] = float(np.asarray(state.time)[0])
    except BaseException:
        bar.close()
        raise
    bar.close("done")
    return state, ke, ends, (fill if fill is not None else _fill(scn, state))


def _angle_variables(res: dict) -> dict:
    deg = {"units": "degree"}
    long = {"repose_angle": "repose angle, geometric (mean of flanks and slices)",
            "repose_angle_spread": "s.d. over slice flanks",
            "repose_angle_image": "repose angle from rendered slab silhouettes (photo routine)",
            "repose_angle_silhouette": "repose angle from whole-pile silhouettes (camera view)"}
    out = {}
    for name in res:
        attrs = {"units": "m"} if name == "pile_height" else {"units": "1"} if name.endswith("fit_r2") else dict(deg)
        if name in long:
            attrs["long_name"] = long[name]
        out[name] = (("run", "replicate"), res[name], attrs)
    return out


def _repose_dataset(scn: Scenario, state, ke, ends, fill, res, wall, store_positions, packing) -> xr.Dataset:
    """The batch's Dataset: angles, pile state, phase times, parameters, provenance attrs."""
    cfg, n_runs, R, B = scn.cfg, scn.n_runs, scn.replicates, len(scn.copy_run)
    xs = scn.sim.sphere_positions(state)
    rad = np.asarray(scn.bodies.sphere_radius)
    pos = np.asarray(state.pos)
    on_plate = ((pos[..., 2] > -1e-3) & (np.hypot(pos[..., 0], pos[..., 1]) <= cfg.plate_extent)).sum(1)
    t_sim = float(np.asarray(state.time)[0])
    per_copy = lambda a: np.asarray(a).reshape(n_runs, R)  # noqa: E731
    data = {
        **_angle_variables(res),
        "final_kinetic_energy": (("run", "replicate"), per_copy(np.asarray(ke, float)), {"units": "J"}),
        "at_rest": (("run", "replicate"), per_copy(np.asarray(ke) < scn.ke_rest)),
        "seeds_on_plate": (("run", "replicate"), per_copy(on_plate).astype(np.int64)),
        "simulated_time": (("run",), np.full(n_runs, t_sim), {"units": "s"}),
        "fill_height": (("run", "replicate"), per_copy(fill["top"]),
                        {"units": "m", "long_name": "top of the highest seed of the settled fill in the cylinder"}),
        "fill_level": (("run", "replicate"), per_copy(fill["level"]),
                       {"units": "m", "long_name": "levelled top of the settled fill (median column top inside 0.8 "
                                                   "of the cylinder radius, jaxdem.measure.fill_level)"}),
        **{f"{name}_end_time": (("run",), np.full(n_runs, t), {"units": "s"})
           for name, t in ends.items() if name != "rest"},
        "wall_seconds": (("run",), np.full(n_runs, wall / n_runs),
                         {"units": "s", "long_name": "batch wall time / runs in batch"}),
        "packing_seed": (("run", "replicate"), per_copy(np.asarray(scn.copy_seeds, np.int64)),
                         {"long_name": "random seed of the initial packing (jaxdem.repose.generate_packing)"}),
    }
    if store_positions:
        data["final_sphere_position"] = (
            ("run", "replicate", "sphere", "xyz"), np.asarray(xs, np.float32).reshape(n_runs, R, -1, 3),
            {"units": "m", "long_name": "final sub-sphere centres (z up, plate at z = 0, cylinder axis at x = y = 0)"})
        data["sphere_radius"] = (("run", "replicate", "sphere"), np.asarray(rad, np.float32).reshape(n_runs, R, -1),
                                 {"units": "m", "long_name": "sub-sphere radius"})
    for name, par in PARAMETERS.items():
        data[name] = (("run",), scn.params_by_name[name], {"units": par.units, "paper_symbol": par.symbol,
                                                            "long_name": par.description})
    coords = {"run": scn.run_ids, "replicate": np.arange(R)}
    if store_positions:
        coords["xyz"] = ["x", "y", "z"]
    ds = xr.Dataset(data, coords=coords)
    t = scn.template
    ds.attrs.update({
        "title": "lifted-cylinder repose angle (jaxdem)",
        "preset": cfg.name,
        "config": json.dumps(cfg.as_dict(), sort_keys=True),
        "rolling_model": cfg.rolling_model,
        "limit_normal_force": int(bool(cfg.limit_normal_force)),
        "contact_model": f"Hertz-Mindlin no-slip, rolling friction {cfg.rolling_model!r}"
                         + (", normal force clipped at 0" if cfg.limit_normal_force else ""),
        "phases": json.dumps([dataclasses.asdict(ph) for ph in phase_protocol(cfg)]),
        "dt": scn.dt,
        "random_seeds": json.dumps(sorted(set(scn.copy_seeds))),
        "packing": packing,
        "seed_template": f"{t.name}: {t.n_spheres} spheres, volume {t.volume:.4g} m^3",
        "youngs_modulus_scale": cfg.stiffness_scale,
        "batch_wall_seconds": wall,
        "sphere_steps": int(np.asarray(state.step)[0]) * rad.shape[1] * B,
        "versions": json.dumps(_versions(), sort_keys=True),
        "source": "jaxdem.repose.simulate_repose",
    })
    return ds


def simulate_repose(
    params: dict | None = None,
    *,
    preset: str | ReposeConfig = "tiny",
    replicates: int = 1,
    seed: int = 0,
    dt: float | None = None,
    run_ids=None,
    progress=True,
    measure_image: bool = True,
    return_state: bool = False,
    packing: str = "shared",
    store_positions: bool = True,
    **config_changes,
):
    """Run the lifted-cylinder test for a batch of parameter sets and replicates; return a Dataset.

    ``params``: name -> scalar or (n_runs,) array (missing names take :data:`DEFAULTS`); ``preset`` a
    preset name or :class:`~jaxdem.presets.ReposeConfig` (``config_changes`` override its fields, e.g.
    ``rolling_model="cdt"``); ``replicates`` random packings per parameter set; ``packing="shared"``:
    replicate r uses seed ``seed + r`` for every run (common random numbers: differences between runs
    are parameter effects plus chaos, identical runs give identical piles); ``packing="per_run"``: every
    run and replicate has its own packing, seed ``seed + 1000 * run_id + r`` (independent replicates, as
    a design's centre points need; the same seeds whatever the batching); ``dt`` (s) fixes the time step
    (default: ``dt_fraction`` of the Rayleigh step for the most critical run of this batch; fix it to
    reuse the compiled program across batches).
    ``progress``: True for a tqdm bar of simulated time, a callable for status text, False for quiet.

    Three steps: :func:`build_scenario` (packings, walls, parameters, compiled simulation),
    :func:`run_protocol` of :func:`phase_protocol` (settle, lift, rest) and the measurement of the piles.

    Returns an ``xarray.Dataset`` with dims ``run`` and ``replicate``: the parameters (per run), the
    repose angle (geometric: ``repose_angle``, ``_left``, ``_right``, ``_spread``, ``_fit_r2``; image:
    ``repose_angle_image``, ...), ``pile_height``, ``final_kinetic_energy``, ``seeds_on_plate``,
    ``at_rest``, ``simulated_time``, ``wall_seconds``, ``packing_seed``, and provenance attrs (among them
    ``rolling_model`` and ``limit_normal_force``); with ``store_positions`` also the final sub-sphere
    centres ``final_sphere_position`` (run, replicate, sphere, xyz; m, float32) and ``sphere_radius`` (m),
    so the piles can be measured again (:func:`remeasure_repose`).
    Raises :class:`jaxdem.campaign.SimulationUnstable` naming the run and step on NaN, seeds leaving
    the domain or an energy blow-up.
    """
    t_wall0 = time.perf_counter()
    cfg = get_preset(preset, **config_changes) if isinstance(preset, str) else (
        preset.replace(**config_changes) if config_changes else preset)
    scn = build_scenario(cfg, params, replicates=replicates, seed=seed, dt=dt, run_ids=run_ids, packing=packing)
    state, ke, ends, fill = run_protocol(scn, phase_protocol(cfg), progress)
    xs = scn.sim.sphere_positions(state)
    res = _measure_piles(xs, np.asarray(scn.bodies.sphere_radius), cfg, scn.n_runs, scn.replicates, measure_image)
    fill_flat = {k: np.asarray(v).reshape(-1) for k, v in fill.items()}
    ds = _repose_dataset(scn, state, ke, ends, fill_flat, res, time.perf_counter() - t_wall0, store_positions, packing)
    if return_state:
        return ds, (scn.sim, state, scn.params)
    return ds


def run_repose_campaign(
    design,
    store,
    *,
    preset: str | ReposeConfig = "reduced",
    replicates: int = 2,
    seed: int = 0,
    batch_size: int = 8,
    defaults: dict | None = None,
    quiet: bool = False,
    measure_image: bool = True,
    packing: str = "shared",
    store_positions: bool = True,
    client=None,
    workers: int | None = None,
    **config_changes,
) -> xr.Dataset:
    """Run a design (CSV/netCDF path, DataFrame, dict or Dataset; see :func:`jaxdem.campaign.load_design`)
    through :func:`simulate_repose` in batches of ``batch_size`` runs, each finished batch appended to the
    netCDF ``store`` atomically; a re-run with the same arguments skips finished runs and resumes.

    ``defaults`` sets parameters the design does not (else :data:`DEFAULTS`).  One time step for the
    whole design (the most critical parameter set) keeps the compiled program the same across batches.
    ``packing``: ``"shared"`` (common random numbers) or ``"per_run"`` (independent packings, seeded by
    run id and replicate, so resuming or rebatching gives the same packings); see :func:`simulate_repose`.

    ``client``: None (batches one after another in this process), ``"local"`` (an embedded Dask
    ``LocalCluster`` of ``workers`` processes, default one per core), a ``dask.distributed.Client``, a
    cluster object or a scheduler address ``"tcp://host:8786"``: one Dask task per batch, only this
    process writes the store (see :func:`jaxdem.campaign.run_campaign`, :mod:`jaxdem.distributed`).
    The store is the same whatever the number of workers (run ids, packings, angles bit for bit).
    """
    from .campaign import load_design, run_campaign

    cfg = get_preset(preset, **config_changes) if isinstance(preset, str) else (
        preset.replace(**config_changes) if config_changes else preset)
    fill = {**DEFAULTS, **(defaults or {})}
    ds_design = load_design(design, allowed=list(PARAMETERS), defaults=fill)
    validate_parameters({k: ds_design[k].values for k in PARAMETERS})
    dt = time_step(cfg, {k: ds_design[k].values for k in PARAMETERS})

    def simulate(batch, progress):
        return simulate_repose(
            {k: batch[k].values for k in PARAMETERS}, preset=cfg, replicates=replicates, seed=seed, dt=dt,
            run_ids=batch["run"].values, progress=False if quiet else progress, measure_image=measure_image,
            packing=packing, store_positions=store_positions)

    config = {"repose_config": cfg.as_dict(), "replicates": int(replicates), "seed": int(seed), "dt": dt,
              "measure_image": bool(measure_image), "packing": packing}
    # measurement settings and the neighbour-list skin do not change the simulated piles (stored, and
    # measured again by the studies): a store may be resumed across changes of them
    ignore = [f"repose_config.{k}" for k in ("n_slices", "slice_width", "n_views", "skin_fraction")]
    # a store written before a ReposeConfig field existed was simulated as with the field's default
    field_defaults = {f"repose_config.{f.name}": f.default for f in dataclasses.fields(ReposeConfig)
                      if f.default is not dataclasses.MISSING}
    return run_campaign(ds_design, simulate, store, batch_size=batch_size, config=config, quiet=quiet,
                        allowed=list(PARAMETERS), config_ignore=ignore, client=client, workers=workers,
                        config_defaults=field_defaults,
                        config_notes={"dt": "the time step, set by the design's most critical parameter set"})
