"""Cylinders: zero-thickness shells of finite height around an axis, moving rigidly with a velocity and
spinning about their axis.

A cylinder is the set of points at distance ``radius`` from its axis (through ``center``, the centre of
its bottom rim, along the unit vector ``axis``) with axial coordinate in [0, height]. A sphere's contact
point is the nearest point of that shell, so spheres inside are pushed inwards (the inner surface),
and the rims (bottom and top edges) act as circular edges, which is what a lifted cylinder's bottom
edge does to the seeds flowing out below it. The geometry is computed in the cylinder's frame
(:func:`axis_frame`; the identity for the vertical axis (0, 0, 1), so a vertical cylinder costs no
rounding). The wall velocity at a contact point c is ``velocity + spin axis x (c - center)``.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .._pytree import batched, pytree_dataclass
from .._vec import dot3, matvec3, rmatvec3


@pytree_dataclass
class Cylinders:
    """Stacked cylinders (a leading batch axis optional): center (Wc, 3) m (bottom rim centre), axis
    (Wc, 3) unit, radius (Wc,) m, height (Wc,) m, velocity (Wc, 3) m/s, spin (Wc,) rad/s (angular
    velocity about the axis, right-handed)."""

    center: object = batched(2)
    axis: object = batched(2)
    radius: object = batched(1)
    height: object = batched(1)
    velocity: object = batched(2)
    spin: object = batched(1)


def make(specs) -> Cylinders:
    """:class:`Cylinders` from dicts ``dict(center=(x, y, z_bottom), radius=R, height=H, axis=(0, 0, 1),
    velocity=(0, 0, 0), spin=0.0)`` (axis normalised; default vertical)."""
    cols = {k: [] for k in ("center", "axis", "radius", "height", "velocity", "spin")}
    for c in specs:
        c = dict(c)
        if not c["radius"] > 0:
            raise ValueError(f"cylinder radius={c['radius']!r} is out of range: allowed > 0 m")
        if not c["height"] > 0:
            raise ValueError(f"cylinder height={c['height']!r} is out of range: allowed > 0 m")
        a = np.asarray(c.get("axis", (0.0, 0.0, 1.0)), float)
        if np.linalg.norm(a) == 0:
            raise ValueError("cylinder axis=(0, 0, 0) is not allowed: give a non-zero vector")
        cols["center"].append(np.asarray(c["center"], float))
        cols["axis"].append(a / np.linalg.norm(a))
        cols["radius"].append(float(c["radius"]))
        cols["height"].append(float(c["height"]))
        cols["velocity"].append(np.asarray(c.get("velocity", (0.0, 0.0, 0.0)), float))
        cols["spin"].append(float(c.get("spin", 0.0)))
    vec = {k: np.array(cols[k]).reshape(-1, 3) for k in ("center", "axis", "velocity")}
    return Cylinders(radius=np.array(cols["radius"]), height=np.array(cols["height"]),
                     spin=np.array(cols["spin"]), **vec)


def count(cylinders: Cylinders) -> int:
    """Number of cylinders."""
    return int(np.shape(cylinders.radius)[-1])


def axis_frame(axis):
    """Orthonormal frames (Wc, 3, 3) whose third column is ``axis`` (Wc, 3) (unit): the first column is
    e_x (e_y for an axis near x) made orthogonal to the axis, the second axis x first. Exactly the
    identity for the axis (0, 0, 1)."""
    ex = jnp.zeros_like(axis).at[:, 0].set(1.0)
    ey = jnp.zeros_like(axis).at[:, 1].set(1.0)
    b = jnp.where((jnp.abs(axis[:, 0]) < 0.9)[:, None], ex, ey)
    e1 = b - dot3(b, axis)[:, None] * axis
    e1 = e1 / jnp.sqrt(dot3(e1, e1))[:, None]
    e2 = jnp.cross(axis, e1)
    return jnp.stack([e1, e2, axis], axis=-1)


def _local_geometry(rel, radius, cyl_radius, height):
    """Overlap (Wc, K) and unit normal (Wc, K, 3) (shell to sphere) in the cylinder frame: rel (Wc, K, 3)
    sphere centres relative to the bottom rim centre (m), radius (Wc, K) m, cyl_radius, height (Wc,) m."""
    rho = jnp.sqrt(rel[..., 0] ** 2 + rel[..., 1] ** 2)
    safe = jnp.maximum(rho, 1e-30)
    er_x, er_y = rel[..., 0] / safe, rel[..., 1] / safe
    zc = jnp.clip(rel[..., 2], 0.0, height[:, None])
    dr = rho - cyl_radius[:, None]
    dz = rel[..., 2] - zc
    dist = jnp.sqrt(dr * dr + dz * dz)
    sd = jnp.maximum(dist, 1e-30)
    nrm = jnp.stack([dr * er_x / sd, dr * er_y / sd, dz / sd], axis=-1)
    return radius - dist, nrm


def geometry(cylinders: Cylinders, offset, x, radius):
    """Contact geometry of one row of spheres per cylinder (one copy).

    Parameters: offset (Wc, 3) m the displacement of each cylinder so far; x (Wc, K, 3) sphere centres
    (m); radius (Wc, K) m. Returns overlap (Wc, K) m (<= 0: no contact), unit normal (Wc, K, 3) from the
    shell to the sphere, and the velocity (Wc, K, 3) m/s of the shell at the contact points
    (translation + spin about the axis).
    """
    c = cylinders.center + offset  # (Wc, 3)
    frame = axis_frame(cylinders.axis)[:, None]  # (Wc, 1, 3, 3)
    rel = x - c[:, None, :]
    delta, nrm = _local_geometry(rmatvec3(frame, rel), radius, cylinders.radius, cylinders.height)
    nrm = matvec3(frame, nrm)
    point = rel - nrm * (radius - 0.5 * delta)[..., None]  # contact point relative to the rim centre
    omega = (cylinders.spin[:, None] * cylinders.axis)[:, None, :]
    return delta, nrm, cylinders.velocity[:, None, :] + jnp.cross(omega, point)
