"""Configurations of the lifted-cylinder repose test: ``paper``, ``paper_100mm``, ``reduced``, ``tiny``.

A :class:`ReposeConfig` is static (hashable): array sizes, geometry, time stepping and stopping rules.
The traced contact/material parameters (friction, restitution, moduli, ...) are not part of it; they
come per run from a design (see :mod:`jaxdem.scenarios.lifted_cylinder.parameters`).  SI units: m, s, kg.

Cylinder size for the ``paper`` preset
--------------------------------------
Tao et al. (2023) generated 2000 seeds and lifted a 100 mm steel cylinder.  2000 seeds of 2.30 mm^3
(2.49 mg at 1085 kg/m^3) are 4.6 cm^3 of solid, about 8.4 cm^3 of loose bulk at a packing fraction of
0.55: in a 100 mm cylinder that is a layer only ~1 mm deep, less than one seed thickness, so lifting the
cylinder cannot form a pile.  (The paper's Fig. 6 shows a pile, so their cylinder must have held
more seeds or been narrower than stated.)  We choose instead the cylinder that 2000 seeds fill to a
height of about 1.5 diameters.  With a packing of 0.55 that would be ``D = 19.2 mm``, but nine-sphere seeds
settled in jaxdem pack at only ~0.26 (measured, :data:`SETTLED_PACKING`; a 9.6 mm cylinder sized with
0.55 filled to ~3.2 diameters): the bulk is ~17.7 cm^3 and ``pi/4 D^2 * 1.5 D`` gives ``D = 24.7 mm``; the
preset uses ``D = 25 mm`` (fill ~36 mm, 1.45 D), so the pile that forms is many seeds high and its flanks
are long enough to fit.  The stated geometry is kept as the preset
``paper_100mm`` (and ``cylinder_diameter`` can be set on any preset).

``reduced`` (this 2-core CPU) uses fewer seeds in a proportionally smaller cylinder (same 1.5 D fill,
12.3 mm for 250 seeds), a
stiffness scaled down by ``stiffness_scale`` (the usual DEM reduction: the time step grows with
1/sqrt(E); the paper's screening found the modulus insignificant for the repose angle) and a larger
fraction of the Rayleigh time step.  Whether its angles stay within 2 degrees of ``paper`` is measured
by ``studies/repose_vs_scale.py``, not assumed.  ``tiny`` is for tests only: a handful of seeds, short
times, the cylinder lifted at 0.2 m/s; its "angle" checks the machinery, not the physics.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

__all__ = ["ReposeConfig", "PRESETS", "get_preset", "resolve_config", "fill_diameter", "SETTLED_PACKING"]


#: Packing fraction of the settled nine-sphere seeds in the cylinder, MEASURED with jaxdem (not the
#: 0.55 of a loose random packing of compact grains): 250 seeds settled 20.4 mm deep in an 11.8 mm
#: cylinder (0.257) and 28-34 mm deep in a 9.6 mm one (~0.26); rerun with
#: ``demcal simulate --preset reduced --config cylinder_diameter=0.0118 --out f.nc`` and read ``fill_height``.
SETTLED_PACKING = 0.26


def fill_diameter(n_seeds: int, seed_volume: float = 2.295e-9, packing: float = SETTLED_PACKING,
                  fill_ratio: float = 1.5):
    """Cylinder diameter (m) that ``n_seeds`` settled seeds fill to ``fill_ratio`` diameters.

    ``seed_volume`` m^3 (default 2.49 mg / 1085 kg/m^3), ``packing`` the settled bulk packing fraction
    (default :data:`SETTLED_PACKING`, measured in jaxdem).
    """
    bulk = n_seeds * seed_volume / packing
    return (4.0 * bulk / (math.pi * fill_ratio)) ** (1.0 / 3.0)


def _rolling_models() -> tuple:
    from ...physics.contact import ROLLING_REGISTRY

    return tuple(ROLLING_REGISTRY)


@dataclass(frozen=True)
class ReposeConfig:
    """Static configuration of a lifted-cylinder run (SI units).

    Geometry: ``cylinder_diameter`` (inner, m) standing on an infinite steel plate at z = 0; seeds are
    generated inside it up to ``generation_height`` (m; 0 = as low as the packing allows).  Seeds:
    ``n_seeds`` nine-sphere seeds (``template``), size scale from a normal of relative s.d. ``size_sd``
    truncated to ``size_range`` (the paper gives only mean sizes; 5 % is our assumption).
    Time: time step ``dt_fraction`` of the Rayleigh step of the smallest sphere (for the stiffest seed
    in the batch); ``stiffness_scale`` multiplies the seed's Young's modulus (1 = as given).  Phases:
    settle inside the cylinder (at most ``settle_time`` s, until at rest), lift at ``lift_speed`` m/s
    until the cylinder's bottom edge is ``lift_clearance`` m above the highest seed, then run to rest
    (at most ``rest_time`` s).  At rest: the seeds' RMS speed is below ``rest_speed`` m/s (a kinetic
    energy criterion: KE < n m v^2 / 2).  Checks (rest, instability) every ``chunk_steps`` steps.
    Neighbour list: Verlet skin ``skin_fraction`` x the largest sphere radius (smaller: fewer listed
    pairs per force evaluation, more frequent rebuilds).  Measurement (:mod:`jaxdem.measure.pile`): ``n_slices``
    slabs of ``slice_width`` m through the pile axis
    (geometric angle); ``n_views`` rendered views, of the same slabs (image angle) and of the whole pile
    (silhouette angle).  Contact model: ``rolling_model`` (``edem`` constant directional torque, LIGGGHTS
    ``cdt``, Ai et al.'s ``epsd`` spring, LIGGGHTS ``epsd2``, ``none``;
    :data:`jaxdem.physics.contact.ROLLING_REGISTRY`), ``rolling_omega_reg`` (rad/s: w/|w| of ``edem`` and
    ``cdt`` shrinks linearly below this speed; LIGGGHTS has no such regularisation) and
    ``limit_normal_force`` (clip the total normal force at 0; default False: restitution = e).
    """

    name: str
    n_seeds: int
    cylinder_diameter: float
    template: str = "green_onion_seed"
    size_sd: float = 0.05
    size_range: tuple = (0.85, 1.15)
    generation_height: float = 0.0
    lift_speed: float = 0.1
    lift_clearance: float = 2e-3
    dt_fraction: float = 0.2
    stiffness_scale: float = 1.0
    settle_time: float = 0.5
    rest_time: float = 2.0
    rest_speed: float = 2e-3
    chunk_steps: int = 2000
    plate_radius: float = 0.0  # 0 = 4 cylinder diameters + 20 mm (for counting seeds on the plate)
    dtype: str = "float32"
    skin_fraction: float = 0.4
    n_slices: int = 24
    slice_width: float = 3e-3
    n_views: int = 24
    rolling_model: str = "edem"
    rolling_omega_reg: float = 0.1
    limit_normal_force: bool = False

    def __post_init__(self):
        checks = [
            ("n_seeds", self.n_seeds >= 1, ">= 1"),
            ("cylinder_diameter", self.cylinder_diameter > 0, "> 0 m"),
            ("lift_speed", self.lift_speed > 0, "> 0 m/s"),
            ("dt_fraction", 0 < self.dt_fraction <= 1, "(0, 1]"),
            ("stiffness_scale", 0 < self.stiffness_scale <= 1, "(0, 1]"),
            ("settle_time", self.settle_time > 0, "> 0 s"),
            ("rest_time", self.rest_time > 0, "> 0 s"),
            ("rest_speed", self.rest_speed > 0, "> 0 m/s"),
            ("chunk_steps", self.chunk_steps >= 1, ">= 1"),
            ("size_sd", self.size_sd >= 0, ">= 0"),
            ("dtype", self.dtype in ("float32", "float64"), "float32 or float64"),
            ("skin_fraction", 0 < self.skin_fraction <= 2, "(0, 2]"),
            ("rolling_model", self.rolling_model in _rolling_models(), f"one of {_rolling_models()}"),
            ("rolling_omega_reg", self.rolling_omega_reg > 0, "> 0 rad/s"),
            ("limit_normal_force",
             isinstance(self.limit_normal_force, (bool, int)) and self.limit_normal_force in (0, 1), "True or False"),
        ]
        for name, ok, allowed in checks:
            if not ok:
                raise ValueError(f"{name}={getattr(self, name)!r} is out of range: allowed {allowed}")

    @property
    def plate_extent(self) -> float:
        """Radius (m) of the plate region on which seeds count as 'on the plate'."""
        return self.plate_radius if self.plate_radius > 0 else 4.0 * self.cylinder_diameter + 0.02

    def replace(self, **changes) -> "ReposeConfig":
        fields = {f.name for f in dataclasses.fields(self)}
        bad = [k for k in changes if k not in fields]
        if bad:
            raise ValueError(f"unknown configuration field(s) {bad}; allowed: {sorted(fields)}")
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


#: the reduced-stiffness protocol (stiffness 0.1, dt 0.4 of Rayleigh, settle 0.3 s, rest 0.6 s) at 250 seeds;
#: ``calibration`` and ``medium`` are this protocol at more seeds in a wider cylinder
_REDUCED = ReposeConfig(
    name="reduced", n_seeds=250, cylinder_diameter=round(fill_diameter(250), 4), dt_fraction=0.4,
    stiffness_scale=0.1, settle_time=0.3, rest_time=0.6, rest_speed=3e-3, chunk_steps=1000,
)

PRESETS = {
    "paper": ReposeConfig(
        name="paper", n_seeds=2000, cylinder_diameter=0.025, dt_fraction=0.2, settle_time=0.6, rest_time=3.0,
        chunk_steps=5000,
    ),
    "paper_100mm": ReposeConfig(
        name="paper_100mm", n_seeds=2000, cylinder_diameter=0.100, dt_fraction=0.2, settle_time=0.6,
        rest_time=3.0, chunk_steps=5000,
    ),
    "reduced": _REDUCED,
    # the calibration scale of this 2-core CPU (issue #20, studies/results/pile_scale/report.md): 1000 seeds
    # fill the cylinder to 1.48 D at the packing 0.29 they settle to; every friction parameter acts in the
    # angle and the least-determined one (friction_pw) gets the most sure information per CPU-hour
    "calibration": _REDUCED.replace(name="calibration", n_seeds=1000,
                                    cylinder_diameter=round(fill_diameter(1000, packing=0.29), 4)),
    # the paper's 2000 seeds at the reduced stiffness and time step (between reduced and paper)
    "medium": _REDUCED.replace(name="medium", n_seeds=2000, cylinder_diameter=round(fill_diameter(2000), 4)),
    "tiny": ReposeConfig(
        name="tiny", n_seeds=24, cylinder_diameter=0.0044,  # machinery only; kept fixed dt_fraction=0.2,
        stiffness_scale=0.01, settle_time=0.04, rest_time=0.06, rest_speed=1e-2, chunk_steps=500,
        lift_speed=0.2, lift_clearance=1e-3,
        n_slices=4, n_views=4,
    ),
}


def get_preset(name: str, **changes) -> ReposeConfig:
    """The preset ``name`` (one of :data:`PRESETS`), optionally with fields changed."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}: allowed {sorted(PRESETS)}")
    cfg = PRESETS[name]
    return cfg.replace(**changes) if changes else cfg


def resolve_config(preset: "str | ReposeConfig", **changes) -> ReposeConfig:
    """The configuration of a run: a preset name (:func:`get_preset`) or a :class:`ReposeConfig`, with
    ``changes`` (field -> value) applied.

    Parameters
    ----------
    preset : str or ReposeConfig
        One of :data:`PRESETS` or a configuration.
    **changes
        Fields to change (unknown ones: ValueError naming them).

    Returns
    -------
    ReposeConfig
    """
    if isinstance(preset, str):
        return get_preset(preset, **changes)
    return preset.replace(**changes) if changes else preset
