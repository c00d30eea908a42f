"""Walls: planes and the thin-shell surface of a finite vertical cylinder, moving with prescribed
velocities, made of their own material (``Params.wall``) and with their own contact history.

Geometry (SI units): a plane is a point and a unit normal pointing into the particle side;
a sphere of radius r touches it when its signed distance h from the plane is in (-r, r)
(overlap r - h). A cylinder is a zero-thickness shell: the set of points at distance ``radius``
from the vertical axis through ``center`` (the centre of its bottom rim) with height in
[0, height]. A sphere's contact point is the nearest point of that shell, so spheres inside are
pushed inwards (the inner surface), and the rims (bottom and top edges) act as circular edges,
which is what a lifted cylinder's bottom edge does to the seeds flowing out below it.
Each wall moves rigidly with its velocity (m/s); the displacement since the start is part of the
state (``State.plane_offset``, ``State.cylinder_offset``), so the velocity can be changed
between ``run`` calls (e.g. 0 while filling, 0.1 m/s upwards while lifting) without recompiling.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .._pytree import pytree_dataclass
from .._vec import dot3


@pytree_dataclass
class Walls:
    """All walls of a system (stacked arrays; leading batch axis optional).

    plane_point (Wp, 3) m, plane_normal (Wp, 3) unit, plane_velocity (Wp, 3) m/s;
    cylinder_center (Wc, 3) m (bottom rim centre), cylinder_radius (Wc,) m,
    cylinder_height (Wc,) m, cylinder_velocity (Wc, 3) m/s. Cylinder axes are vertical (z).
    """

    plane_point: object
    plane_normal: object
    plane_velocity: object
    cylinder_center: object
    cylinder_radius: object
    cylinder_height: object
    cylinder_velocity: object

    @property
    def n_planes(self) -> int:
        return int(np.shape(self.plane_point)[-2])

    @property
    def n_cylinders(self) -> int:
        return int(np.shape(self.cylinder_radius)[-1])

    @property
    def n_walls(self) -> int:
        return self.n_planes + self.n_cylinders


def make_walls(planes=(), cylinders=()) -> Walls:
    """Build :class:`Walls` from lists of dicts or tuples.

    planes: ``dict(point=(x, y, z), normal=(nx, ny, nz), velocity=(0, 0, 0))`` (normal is
    normalised; it points to where the particles are).
    cylinders: ``dict(center=(x, y, z_bottom), radius=R, height=H, velocity=(0, 0, 0))``.
    """
    pp, pn, pv = [], [], []
    for p in planes:
        p = dict(p)
        n = np.asarray(p["normal"], float)
        if np.linalg.norm(n) == 0:
            raise ValueError("plane normal=(0, 0, 0) is not allowed: give a non-zero vector")
        pp.append(np.asarray(p["point"], float))
        pn.append(n / np.linalg.norm(n))
        pv.append(np.asarray(p.get("velocity", (0.0, 0.0, 0.0)), float))
    cc, cr, ch, cv = [], [], [], []
    for c in cylinders:
        c = dict(c)
        if not c["radius"] > 0:
            raise ValueError(f"cylinder radius={c['radius']!r} is out of range: allowed > 0 m")
        if not c["height"] > 0:
            raise ValueError(f"cylinder height={c['height']!r} is out of range: allowed > 0 m")
        cc.append(np.asarray(c["center"], float))
        cr.append(float(c["radius"]))
        ch.append(float(c["height"]))
        cv.append(np.asarray(c.get("velocity", (0.0, 0.0, 0.0)), float))
    z3 = np.zeros((0, 3))
    return Walls(
        plane_point=np.array(pp).reshape(-1, 3) if pp else z3,
        plane_normal=np.array(pn).reshape(-1, 3) if pn else z3,
        plane_velocity=np.array(pv).reshape(-1, 3) if pv else z3,
        cylinder_center=np.array(cc).reshape(-1, 3) if cc else z3,
        cylinder_radius=np.array(cr),
        cylinder_height=np.array(ch),
        cylinder_velocity=np.array(cv).reshape(-1, 3) if cv else z3,
    )


def wall_geometry(walls: Walls, plane_offset, cylinder_offset, x, radius):
    """Contact geometry of every sphere with every wall (one copy, no batch axis).

    x (S, 3) sphere centres, radius (S,). Returns overlap (W, S) (<= 0: no contact), unit
    normal (W, S, 3) pointing from the wall to the sphere centre, and the wall velocity (W, 1, 3).
    Planes come first, then cylinders.
    """
    W = walls.n_walls
    xw = jnp.broadcast_to(x[None], (W,) + x.shape)
    rw = jnp.broadcast_to(radius[None], (W,) + radius.shape)
    return wall_geometry_rows(walls, plane_offset, cylinder_offset, xw, rw)


def wall_geometry_rows(walls: Walls, plane_offset, cylinder_offset, x, radius):
    """Like :func:`wall_geometry` for one row of spheres per wall: x (W, K, 3), radius (W, K)
    (e.g. each wall's candidate list). Spheres behind a plane (centre more than r behind it) get
    overlap -1 m (never in contact)."""
    Wp = walls.plane_point.shape[0]
    outs_d, outs_n, outs_v = [], [], []
    if Wp:
        p = walls.plane_point + plane_offset  # (Wp, 3)
        nrm = walls.plane_normal
        xp, rp = x[:Wp], radius[:Wp]
        h = dot3(nrm[:, None, :], xp - p[:, None, :])  # (Wp, K)
        delta = jnp.where(h > -rp, rp - h, -1.0)
        outs_d.append(delta)
        outs_n.append(jnp.broadcast_to(nrm[:, None, :], delta.shape + (3,)))
        outs_v.append(walls.plane_velocity[:, None, :])
    if walls.cylinder_radius.shape[0]:
        c = walls.cylinder_center + cylinder_offset  # (Wc, 3)
        rel = x[Wp:] - c[:, None, :]  # (Wc, K, 3)
        rho = jnp.sqrt(rel[..., 0] ** 2 + rel[..., 1] ** 2)
        safe = jnp.maximum(rho, 1e-30)
        er_x, er_y = rel[..., 0] / safe, rel[..., 1] / safe
        zc = jnp.clip(rel[..., 2], 0.0, walls.cylinder_height[:, None])
        dr = rho - walls.cylinder_radius[:, None]
        dz = rel[..., 2] - zc
        dist = jnp.sqrt(dr * dr + dz * dz)
        sd = jnp.maximum(dist, 1e-30)
        nrm = jnp.stack([dr * er_x / sd, dr * er_y / sd, dz / sd], axis=-1)
        outs_d.append(radius[Wp:] - dist)
        outs_n.append(nrm)
        outs_v.append(walls.cylinder_velocity[:, None, :])
    if not outs_d:
        K = x.shape[1]
        return jnp.zeros((0, K), x.dtype), jnp.zeros((0, K, 3), x.dtype), jnp.zeros((0, 1, 3), x.dtype)
    return jnp.concatenate(outs_d, 0), jnp.concatenate(outs_n, 0), jnp.concatenate(outs_v, 0)
