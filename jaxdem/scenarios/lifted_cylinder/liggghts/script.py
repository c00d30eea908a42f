"""The LIGGGHTS input script of the lifted-cylinder twin and everything it is given: the configuration LIGGGHTS can
express (:func:`check_config`), the seed template and the cylinder mesh as files, the scenario's numbers
(:func:`scenario`), the cost model and time limit of a pile, the random seeds, the ``-var`` values and the command
line of one pile.  The input itself is ``lifted_cylinder.in`` beside this file (package data)."""
from __future__ import annotations

import dataclasses
import math
import re
import shutil
from pathlib import Path

import numpy as np

from ..config import SETTLED_PACKING, ReposeConfig


#: the LIGGGHTS input of the twin (package data)
INPUT = Path(__file__).resolve().parent / "lifted_cylinder.in"
#: size classes in the input (scale1..5, w1..5)
NCLASSES = 5
#: facets around the mesh cylinder (vertices 13 um outside the radius at 12.3 mm)
CYL_SEGMENTS = 48
#: m, height of one row of facets (the moving mesh costs per triangle)
CYL_ROW = 10e-3
#: solid fraction of the insertion region (insert/pack needs a loose one); short insertions retry 1.5x taller
INSERT_FRACTION = 0.25
INSERT_TRIES = 4
#: jaxdem rolling_model -> LIGGGHTS rolling_friction. ``cdt_notorsion`` and ``epsd2`` are LIGGGHTS' models term by
#: term (the torque twin, ``studies/rolling_twin.py``); jaxdem's ``cdt`` keeps the torsion part that LIGGGHTS' default
#: ``cdt`` removes (it is ``cdt torsionTorque on``, which this input does not write): the pair kept from #21
ROLLING = {"cdt": "cdt", "cdt_notorsion": "cdt", "epsd2": "epsd2", "none": "off"}
#: the particle-distribution seed of the benchmark twin (a prime > 10000, as LIGGGHTS wants)
SIZE_SEED = 32452843
_PRIME_BASE = 104729
#: cost model of one 1-rank pile (s): per step, plus per sphere and step (LIGGGHTS 3.8, this 2-core EPYC:
#: tiny 0.7 ms/step with 216 spheres, reduced 0.8 ms/step with 2250; the moving mesh and the box dominate)
STEP_SECONDS, SPHERE_STEP_SECONDS = 6e-4, 1e-7
#: default time limit = this x the expected cost, at least MIN_TIMEOUT s
TIMEOUT_FACTOR, MIN_TIMEOUT = 10.0, 60.0
#: ReposeConfig fields the input expresses (or that only the measurement / jaxdem's arrays use); any other
#: field must keep its default
EXPRESSED = frozenset({
    "name", "n_seeds", "cylinder_diameter", "template", "size_sd", "size_range", "generation_height", "lift_speed",
    "lift_clearance", "dt_fraction", "stiffness_scale", "settle_time", "rest_time", "rest_speed", "chunk_steps",
    "plate_radius", "skin_fraction", "n_slices", "slice_width", "n_views", "rolling_model", "limit_normal_force",
    # jaxdem's floating point: LIGGGHTS always computes in double precision
    "dtype",
})


# ---- the configuration -----------------------------------------------------------------------------

def check_config(cfg: ReposeConfig) -> ReposeConfig:
    """``cfg`` if LIGGGHTS can run it, else ValueError in one line naming the field.

    ``rolling_model`` must be one of :data:`ROLLING` (``edem``, jaxdem's default, is refused with the
    suggestion ``--config rolling_model=cdt``); every field outside :data:`EXPRESSED` must keep its
    default; ``template`` must be ``green_onion_seed`` (LIGGGHTS refuses a one-sphere multisphere).
    """
    if cfg.rolling_model == "edem":
        raise ValueError("rolling_model=edem (the default) has no LIGGGHTS equivalent: use --config rolling_model=cdt "
                         "(or epsd2, or none)")
    if cfg.rolling_model == "epsd":
        raise ValueError("rolling_model=epsd (Ai et al.'s spring 2.25 k_n mu_r^2 R*^2, no dashpot) has no LIGGGHTS "
                         "equivalent: use --config rolling_model=epsd2 (LIGGGHTS epsd2, k_t R*^2) or cdt")
    if cfg.rolling_model not in ROLLING:
        raise ValueError(f"rolling_model={cfg.rolling_model} cannot be written for LIGGGHTS: allowed {sorted(ROLLING)}")
    for f in dataclasses.fields(cfg):
        if f.name not in EXPRESSED and f.default is not dataclasses.MISSING and getattr(cfg, f.name) != f.default:
            raise ValueError(f"{f.name}={getattr(cfg, f.name)!r} cannot be expressed in the LIGGGHTS input: "
                             f"leave it at its default ({f.default!r}) with --engine liggghts")
    if cfg.template != "green_onion_seed":  # LIGGGHTS refuses a one-sphere multisphere template
        raise ValueError(f"template={cfg.template!r} cannot be expressed in the LIGGGHTS input (fix "
                         "particletemplate/multisphere needs several spheres): allowed green_onion_seed")
    return cfg


def _template(cfg: ReposeConfig):
    from ..build import _template as build_template

    return build_template(cfg)


def size_classes(cfg: ReposeConfig, n: int = NCLASSES):
    """(scales (n,), number fractions (n,)): the preset's truncated-normal size factor in ``n``
    equal-probability classes, each represented by its conditional mean."""
    if cfg.size_sd <= 0:
        return np.ones(n), np.full(n, 1.0 / n)
    from scipy.special import ndtr, ndtri  # normal cdf and its inverse

    def pdf(z):
        return np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)

    lo, hi = cfg.size_range
    sd = cfg.size_sd
    a, b = ndtr((lo - 1) / sd), ndtr((hi - 1) / sd)
    edges = 1.0 + sd * ndtri(a + (b - a) * np.linspace(0, 1, n + 1))  # equal-probability class edges
    edges[0], edges[-1] = lo, hi
    za, zb = (edges[:-1] - 1) / sd, (edges[1:] - 1) / sd
    # conditional mean of a normal in [za, zb]: mu + sd (phi(za) - phi(zb)) / (Phi(zb) - Phi(za))
    scales = 1.0 + sd * (pdf(za) - pdf(zb)) / (ndtr(zb) - ndtr(za))
    return scales, np.full(n, 1.0 / n)


def template_text(template=None) -> str:
    """A jaxdem seed template (default ``green_onion_seed()``) as a LIGGGHTS multisphere file (x y z r in mm)."""
    if template is None:
        from ....physics.shapes import green_onion_seed

        template = green_onion_seed()
    lines = [f"# jaxdem seed template {template.name}: x y z r (mm), principal body frame, COM at origin"]
    lines += [f"{o[0]:.9f} {o[1]:.9f} {o[2]:.9f} {r:.9f}" for o, r in zip(template.offsets * 1e3,
                                                                       template.radii * 1e3)]
    return "\n".join(lines) + "\n"


def cylinder_stl(radius: float, height: float, segments: int = CYL_SEGMENTS, row: float = CYL_ROW,
                 name: str = "cylinder") -> str:
    """ASCII STL of an open cylinder (side wall only) on z = 0 .. height, axis x = y = 0 (m).

    The ``segments`` flat facets are tangent to the circle of ``radius`` (vertices at radius /
    cos(pi/segments)), so no point of the wall is closer to the axis than ``radius``; rows of about
    ``row`` m keep the triangles compact.  Normals point to the axis."""
    rv = radius / math.cos(math.pi / segments)
    nz = max(1, int(math.ceil(height / row)))
    zs = np.linspace(0.0, height, nz + 1)
    th = 2 * math.pi * np.arange(segments + 1) / segments
    out = [f"solid {name}"]

    def facet(n, a, b, c):
        out.append(f"  facet normal {n[0]:.9e} {n[1]:.9e} {n[2]:.9e}")
        out.append("    outer loop")
        out.extend(f"      vertex {p[0]:.9e} {p[1]:.9e} {p[2]:.9e}" for p in (a, b, c))
        out.append("    endloop")
        out.append("  endfacet")

    for i in range(segments):
        t0, t1 = th[i], th[i + 1]
        tm = 0.5 * (t0 + t1)
        n = (-math.cos(tm), -math.sin(tm), 0.0)
        p0 = (rv * math.cos(t0), rv * math.sin(t0))
        p1 = (rv * math.cos(t1), rv * math.sin(t1))
        for j in range(nz):
            z0, z1 = zs[j], zs[j + 1]
            facet(n, (*p0, z0), (*p1, z1), (*p1, z0))
            facet(n, (*p0, z0), (*p0, z1), (*p1, z1))
    out.append(f"endsolid {name}")
    return "\n".join(out) + "\n"


def read_stl(text: str) -> np.ndarray:
    """Triangles (n, 3, 3) of an ASCII STL."""
    v = [list(map(float, ln.split()[1:4])) for ln in text.splitlines() if ln.strip().startswith("vertex")]
    return np.asarray(v).reshape(-1, 3, 3)


def scenario(cfg: ReposeConfig, dt: float, insert_fraction: float = INSERT_FRACTION) -> dict:
    """Everything the input needs from the configuration (SI units), the numbers jaxdem uses; JSON-able.

    ``dt`` the time step (s; :func:`~jaxdem.scenarios.lifted_cylinder.time_step`).  The insertion region is
    the cylinder less 0.1 mm, ``insert_fraction`` solid counted in the part of it the seed centres can
    reach (``fix insert/pack`` keeps each seed's bounding sphere inside it and needs a loose fill).
    """
    from ....physics.materials import Material

    t = _template(cfg)
    scales, weights = size_classes(cfg)
    s3 = float(np.sum(weights * scales**3))
    R = 0.5 * cfg.cylinder_diameter
    bound = float(t.bounding_radius) * float(scales.max())
    r_ins = R - 0.1e-3
    r_eff = max(r_ins - bound, 0.5 * r_ins)
    solid = cfg.n_seeds * float(t.volume) * s3
    z_ins = solid / (insert_fraction * math.pi * r_eff**2)
    bulk = solid / SETTLED_PACKING
    reach = 1.3 * max(R, (3.0 * bulk / (math.pi * math.tan(math.radians(15.0)))) ** (1.0 / 3.0)) + 5e-3
    steel = Material.steel()
    scn = dict(
        preset=cfg.name, n_seeds=cfg.n_seeds, n_spheres=int(t.n_spheres), cylinder_radius=R, dt=float(dt),
        bounding_radius=bound, seed_volume=float(t.volume) * s3, size_scales=scales.tolist(),
        size_weights=weights.tolist(), insert_radius=r_ins, insert_fraction=insert_fraction,
        half_width=max(reach, cfg.plate_extent) + 5e-3, generation_height=cfg.generation_height,
        skin=cfg.skin_fraction * float(t.radii.max()) * float(scales.max()),
        chunk=cfg.chunk_steps, nsettle=int(math.ceil(cfg.settle_time / dt)), nrest=int(math.ceil(cfg.rest_time / dt)),
        vlift=cfg.lift_speed, clearance=cfg.lift_clearance, rest_speed=cfg.rest_speed,
        stiffness_scale=cfg.stiffness_scale, steel=dict(density=float(steel.density),
                                                        youngs_modulus=float(steel.youngs_modulus),
                                                        poisson_ratio=float(steel.poisson_ratio)),
        plate_extent=cfg.plate_extent, n_slices=cfg.n_slices, slice_width=cfg.slice_width, n_views=cfg.n_views,
        rolling_model=cfg.rolling_model, limit_normal_force=bool(cfg.limit_normal_force),
    )
    return with_insert_height(scn, z_ins)


def with_insert_height(scn: dict, z_ins: float) -> dict:
    """The scenario with an insertion region ``z_ins`` m high, and the cylinder and box heights that go
    with it: as in jaxdem, the wall is ``col_height + 0.05`` m high with ``col_height`` = top of the
    initial seeds (+ 2 bounding radii) + 5 mm (at least ``generation_height``); the box holds the
    cylinder lifted clear of any fill."""
    b = scn["bounding_radius"]
    col_height = max(z_ins + 2 * b + 5e-3, scn.get("generation_height", 0.0))
    cyl_height = col_height + 0.05
    lift_max = z_ins + 2 * b + scn["clearance"]
    h = scn["half_width"]
    return dict(scn, insert_height=z_ins, cylinder_height=cyl_height,
                box=dict(xlo=-h, xhi=h, zlo=-2e-3, zhi=cyl_height + lift_max + 5e-3))


def expected_pile_seconds(scn: dict) -> float:
    """Expected wall time (s) of one 1-rank pile: the protocol's longest run in steps (settle and rest at
    their maxima, the lift from the top of the insertion region) x (:data:`STEP_SECONDS` +
    :data:`SPHERE_STEP_SECONDS` x spheres), i.e. grows with n_seeds x simulated time / dt."""
    lift = (scn["insert_height"] + 2 * scn["bounding_radius"] + scn["clearance"]) / scn["vlift"]
    steps = scn["nsettle"] + scn["nrest"] + lift / scn["dt"]
    return steps * (STEP_SECONDS + SPHERE_STEP_SECONDS * scn["n_seeds"] * scn["n_spheres"])


def default_timeout(scn: dict) -> float:
    """The default time limit of one pile (s): :data:`TIMEOUT_FACTOR` x :func:`expected_pile_seconds`, at
    least :data:`MIN_TIMEOUT` (tiny: ~2 min, reduced: ~15 min)."""
    return max(MIN_TIMEOUT, TIMEOUT_FACTOR * expected_pile_seconds(scn))


# ---- the -var values -------------------------------------------------------------------------------

def _is_prime(k: int) -> bool:
    return k > 1 and all(k % d for d in range(2, int(k**0.5) + 1))


def _prime_after(k: int) -> int:
    k += 1
    while not _is_prime(k):
        k += 1
    return k


def insertion_seed(packing_seed: int, offset: int = 0) -> int:
    """The prime random seed (> 10000, < 2^31) of ``fix insert/pack`` for jaxdem's packing seed: the
    first prime after 104729 + 1000 x (seed mod 2e6) (+ ``offset``); distinct seeds give distinct primes
    (prime gaps here are far below 1000)."""
    return _prime_after(_PRIME_BASE + 1000 * (int(packing_seed) % 2_000_000) + int(offset))


def size_seed(packing_seed: int) -> int:
    """The prime seed of the size-class draw (``particledistribution``) for jaxdem's packing seed."""
    return insertion_seed(packing_seed, offset=500)


def rest_energy(scn: dict, density: float) -> float:
    """At-rest threshold (J): jaxdem's ``n m rest_speed^2 / 2`` with the mean seed mass."""
    return 0.5 * scn["n_seeds"] * density * scn["seed_volume"] * scn["rest_speed"] ** 2


def liggghts_variables(scn: dict, params: dict, insert_seed: int, outdir, stem: str, sizes: int = SIZE_SEED) -> dict:
    """The ``-var`` values of the input for one pile (name -> text); ``params`` the nine parameters (floats)."""
    outdir = Path(outdir)
    v = dict(outdir=outdir, stem=stem, template=outdir / template_name(scn), cylmesh=outdir / cylinder_name(scn),
             nseeds=scn["n_seeds"], nspheres=scn["n_spheres"], seed=int(insert_seed), sizeseed=int(sizes),
             xlo=scn["box"]["xlo"], xhi=scn["box"]["xhi"], zlo=scn["box"]["zlo"], zhi=scn["box"]["zhi"],
             rins=scn["insert_radius"], zins=scn["insert_height"],
             fillmax=scn["insert_height"] + 2 * scn["bounding_radius"],
             density=params["density"], E_seed=params["youngs_modulus"] * scn["stiffness_scale"],
             nu_seed=params["poisson_ratio"], E_steel=scn["steel"]["youngs_modulus"],
             nu_steel=scn["steel"]["poisson_ratio"],
             e_pp=params["restitution_pp"], e_pw=params["restitution_pw"], mu_pp=params["friction_pp"],
             mu_pw=params["friction_pw"], mur_pp=params["rolling_friction_pp"], mur_pw=params["rolling_friction_pw"],
             rolling=ROLLING[scn["rolling_model"]], limitforce="on" if scn["limit_normal_force"] else "off",
             dt=scn["dt"], skin=scn["skin"], chunk=scn["chunk"], nsettle=scn["nsettle"],
             nrest=scn["nrest"], vlift=scn["vlift"], clearance=scn["clearance"],
             ke_rest=rest_energy(scn, float(params["density"])), thermo_every=scn["chunk"])
    for k, (s, w) in enumerate(zip(scn["size_scales"], scn["size_weights"]), start=1):
        v[f"scale{k}"] = s * 1e-3  # template in mm
        v[f"w{k}"] = w
    return {k: (f"{x:.10g}" if isinstance(x, float) else str(x)) for k, x in v.items()}


def cylinder_name(scn: dict) -> str:
    """The STL's file name (its height in it: a taller insertion gets its own)."""
    return f"cylinder_{scn['cylinder_height'] * 1e3:.2f}mm.stl"


def template_name(scn: dict) -> str:
    """The multisphere template's file name (``seed9.multisphere`` for the nine-sphere seed)."""
    return f"seed{scn['n_spheres']}.multisphere"


def input_variables() -> set:
    """Names of the ``index`` variables the input declares."""
    return set(re.findall(r"^variable\s+(\S+)\s+index\s", INPUT.read_text(), flags=re.M))


def liggghts_command(exe, variables: dict, ranks: int = 1, input_file=INPUT) -> list:
    """The command line of one LIGGGHTS run of ``input_file`` (default: the lifted-cylinder pile) with
    ``-var`` ``variables`` (``mpirun -np ranks`` in front for ``ranks`` > 1)."""
    cmd = [str(exe), "-in", str(input_file), "-log", "none", "-echo", "none"]
    for k, v in variables.items():
        cmd += ["-var", k, str(v)]
    if ranks > 1:
        mpirun = shutil.which("mpirun")
        if mpirun is None:
            raise RuntimeError("mpirun not found: install openmpi-bin for the multi-rank LIGGGHTS runs")
        cmd = [mpirun, "--allow-run-as-root", "--oversubscribe", "-np", str(ranks)] + cmd
    return cmd


def write_inputs(scn: dict, outdir, template=None) -> None:
    """Seed template and cylinder STL into ``outdir`` (rewritten only when they change)."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    for name, text in ((template_name(scn), template_text(template)),
                       (cylinder_name(scn), cylinder_stl(scn["cylinder_radius"], scn["cylinder_height"]))):
        p = outdir / name
        if not p.exists() or p.read_text() != text:
            p.write_text(text)
