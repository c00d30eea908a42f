"""Pytrees of a simulation: body geometry (``Bodies``) and the dynamic ``State`` (the neighbour list,
``NeighborList``, lives in :mod:`jaxdem.physics.neighbors`).

Conventions: N rigid bodies (clumps; a single sphere is a one-sphere clump), S spheres in total,
spheres stored grouped by body (``sphere_body`` is non-decreasing). Positions are body centres
of mass (m), ``quat`` the body-to-world rotation as a unit quaternion (w, x, y, z), ``angmom``
the angular momentum about the COM in the WORLD frame (kg m^2/s). Inside a ``Simulation``
every array carries a leading batch axis B (one entry per independent copy).
"""
from __future__ import annotations

import numpy as np

from ._pytree import batched, pytree_dataclass
from .neighbors import NeighborList
from .shapes import ClumpTemplate


@pytree_dataclass
class Bodies:
    """Geometry of all particles (per unit density; multiply by density for mass).

    sphere_body (S,) int32: body of each sphere (non-decreasing); sphere_offset (S, 3) m: sphere
    centre in the body frame; sphere_radius (S,) m; volume (N,) m^3 (union of the spheres);
    inertia (N, 3) m^5: principal moments per unit density (body frame = principal frame).
    """

    sphere_body: object = batched(1)
    sphere_offset: object = batched(2)
    sphere_radius: object = batched(1)
    volume: object = batched(1)
    inertia: object = batched(2)

    @property
    def n_bodies(self) -> int:
        return int(np.shape(self.volume)[-1])

    @property
    def n_spheres(self) -> int:
        return int(np.shape(self.sphere_radius)[-1])

    @classmethod
    def from_templates(cls, templates, scales=None, n=None) -> "Bodies":
        """Bodies from one template repeated (``n`` times or ``len(scales)`` times) or a list of
        templates (one per body); ``scales`` (N,) are per-body size factors (dimensionless)."""
        if isinstance(templates, ClumpTemplate):
            count = len(scales) if scales is not None else n
            if count is None:
                raise ValueError("give n or scales when passing a single template")
            templates = [templates] * int(count)
        templates = list(templates)
        if scales is None:
            scales = np.ones(len(templates))
        scales = np.asarray(scales, float)
        if scales.shape != (len(templates),):
            raise ValueError(f"scales has shape {scales.shape}; expected ({len(templates)},)")
        if np.any(scales <= 0):
            raise ValueError(f"scales={scales.min()!r} is out of range: allowed > 0")
        sb, so, sr, vol, ine = [], [], [], [], []
        for k, (t, s) in enumerate(zip(templates, scales)):
            t = t.scaled(s)
            sb.append(np.full(t.n_spheres, k, np.int32))
            so.append(t.offsets)
            sr.append(t.radii)
            vol.append(t.volume)
            ine.append(t.inertia)
        return cls(
            sphere_body=np.concatenate(sb).astype(np.int32),
            sphere_offset=np.concatenate(so),
            sphere_radius=np.concatenate(sr),
            volume=np.asarray(vol),
            inertia=np.asarray(ine),
        )


@pytree_dataclass
class State:
    """Dynamic state of one copy (a leading batch axis inside a ``Simulation``).

    pos, vel (N, 3) m, m/s; quat (N, 4); angmom (N, 3) kg m^2/s world frame; force, torque (N, 3) N,
    N m: the total at the current positions (used by the next half kick); wall_offset (W, 3): wall
    displacements so far (m; the walls in :data:`~jaxdem.physics.walls.WALL_KINDS` order); time (s);
    step; nbr: the :class:`~jaxdem.physics.neighbors.NeighborList`; hist_t (P, 3):
    tangential spring displacement of each listed pair (m); hist_r (P, 3): rolling spring torque
    (N m, EPSD model only); wall_hist_t, wall_hist_r (W, S, 3): the same per wall and sphere.
    """

    pos: object
    vel: object
    quat: object
    angmom: object
    force: object
    torque: object
    wall_offset: object
    time: object
    step: object
    nbr: NeighborList
    hist_t: object
    hist_r: object
    wall_hist_t: object
    wall_hist_r: object
