"""Planes: a point and a unit normal pointing into the particle side, moving rigidly with a velocity.

A sphere of radius r touches a plane when its signed distance h from it is in (-r, r) (overlap r - h);
spheres whose centre is more than r behind it get overlap -1 m (never in contact).
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .._pytree import batched, pytree_dataclass
from .._vec import dot3


@pytree_dataclass
class Planes:
    """Stacked planes (a leading batch axis optional): point (Wp, 3) m, normal (Wp, 3) unit (towards the
    particles), velocity (Wp, 3) m/s."""

    point: object = batched(2)
    normal: object = batched(2)
    velocity: object = batched(2)


def make(specs) -> Planes:
    """:class:`Planes` from dicts ``dict(point=(x, y, z), normal=(nx, ny, nz), velocity=(0, 0, 0))``
    (normal normalised; it points to where the particles are)."""
    pp, pn, pv = [], [], []
    for p in specs:
        p = dict(p)
        n = np.asarray(p["normal"], float)
        if np.linalg.norm(n) == 0:
            raise ValueError("plane normal=(0, 0, 0) is not allowed: give a non-zero vector")
        pp.append(np.asarray(p["point"], float))
        pn.append(n / np.linalg.norm(n))
        pv.append(np.asarray(p.get("velocity", (0.0, 0.0, 0.0)), float))
    z3 = np.zeros((0, 3))
    return Planes(point=np.array(pp).reshape(-1, 3) if pp else z3, normal=np.array(pn).reshape(-1, 3) if pn else z3,
                  velocity=np.array(pv).reshape(-1, 3) if pv else z3)


def count(planes: Planes) -> int:
    """Number of planes."""
    return int(np.shape(planes.point)[-2])


def geometry(planes: Planes, offset, x, radius):
    """Contact geometry of one row of spheres per plane (one copy).

    Parameters: offset (Wp, 3) m the displacement of each plane so far; x (Wp, K, 3) sphere centres (m);
    radius (Wp, K) m. Returns overlap (Wp, K) m (<= 0: no contact), unit normal (Wp, K, 3) from the
    plane to the sphere and the plane's velocity (Wp, 1, 3) m/s (the same at every point).
    """
    p = planes.point + offset  # (Wp, 3)
    nrm = planes.normal
    h = dot3(nrm[:, None, :], x - p[:, None, :])  # (Wp, K)
    delta = jnp.where(h > -radius, radius - h, -1.0)
    return delta, jnp.broadcast_to(nrm[:, None, :], delta.shape + (3,)), planes.velocity[:, None, :]
