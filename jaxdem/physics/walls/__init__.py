"""Walls: one registry of wall kinds (planes, cylinders), each a module with a stacked pytree, a
``make`` from dicts, a ``count`` and a ``geometry``; all walls are made of their own material
(``Params.wall``) and keep their own contact history.

Walls are stacked along one wall axis W, the kinds in :data:`WALL_KINDS` order (planes first, then
cylinders). Each wall moves rigidly with its velocity (m/s); its displacement since the start is
``State.wall_offset`` (W, 3), so the velocity can be changed between ``run`` calls (e.g. 0 while
filling, 0.1 m/s upwards while lifting) without recompiling. A cylinder may also spin about its
axis: its surface velocity at the contact point then has the omega x r term.

To add a wall kind: write its module (a :func:`~jaxdem.physics._pytree.pytree_dataclass` with
:func:`~jaxdem.physics._pytree.batched` fields, ``make(specs)``, ``count(walls)`` and
``geometry(walls, offset (Wk, 3), x (Wk, K, 3), radius (Wk, K)) -> (overlap (Wk, K), unit normal from
the wall to the sphere (Wk, K, 3), surface velocity at the contact point (Wk, K or 1, 3))``) and add
one line to :data:`WALL_KINDS`; ``make_walls(<plural>=[...])`` then builds it.
"""
from __future__ import annotations

from typing import Callable, NamedTuple

import jax.numpy as jnp

from .._pytree import pytree_dataclass
from . import cylinder, plane
from .cylinder import Cylinders
from .plane import Planes

__all__ = ["WALL_KINDS", "WallKind", "Walls", "Planes", "Cylinders", "make_walls", "wall_geometry",
           "wall_geometry_rows"]


class WallKind(NamedTuple):
    """A registry entry: the ``make_walls`` keyword (plural), and the kind's make, count, geometry."""

    plural: str
    make: Callable
    count: Callable
    geometry: Callable


#: wall kinds by name, in their order along the wall axis
WALL_KINDS = {
    "plane": WallKind("planes", plane.make, plane.count, plane.geometry),
    "cylinder": WallKind("cylinders", cylinder.make, cylinder.count, cylinder.geometry),
}


@pytree_dataclass
class Walls:
    """All walls of a system: ``kinds`` maps a kind name of :data:`WALL_KINDS` to its stacked pytree
    (e.g. :class:`~jaxdem.physics.walls.plane.Planes`); a leading batch axis is optional."""

    kinds: dict

    def __getattr__(self, name):
        """``walls.planes``, ``walls.cylinders``: the stacked pytree of a kind by its plural name."""
        plural = {k.plural: n for n, k in WALL_KINDS.items()}
        if name in plural:
            return self.kinds[plural[name]]
        raise AttributeError(name)

    def count(self, kind: str) -> int:
        """Number of walls of ``kind``."""
        return WALL_KINDS[kind].count(self.kinds[kind])

    @property
    def n_planes(self) -> int:
        """Number of planes."""
        return self.count("plane")

    @property
    def n_cylinders(self) -> int:
        """Number of cylinders."""
        return self.count("cylinder")

    @property
    def n_walls(self) -> int:
        """Number of walls W of all kinds."""
        return sum(self.count(k) for k in self.kinds)

    def velocity(self):
        """Translation velocities (W, 3) m/s of all walls (one copy)."""
        parts = [self.kinds[k].velocity for k in WALL_KINDS if k in self.kinds]
        return jnp.concatenate(parts, 0) if parts else jnp.zeros((0, 3))


def make_walls(**specs) -> Walls:
    """:class:`Walls` from lists of dicts per kind, by the kind's plural name: ``planes=[dict(point=...,
    normal=..., velocity=...)]``, ``cylinders=[dict(center=..., radius=..., height=..., axis=(0, 0, 1),
    velocity=..., spin=0.0)]`` (see the kinds' ``make``)."""
    plural = {k.plural: n for n, k in WALL_KINDS.items()}
    bad = [k for k in specs if k not in plural]
    if bad:
        raise ValueError(f"unknown wall kind(s) {bad}; allowed: {sorted(plural)}")
    return Walls({name: kind.make(specs.get(kind.plural, ())) for name, kind in WALL_KINDS.items()})


def wall_geometry_rows(walls: Walls, offset, x, radius):
    """Contact geometry of one row of spheres per wall (one copy): x (W, K, 3) m, radius (W, K) m (e.g.
    each wall's candidate list), offset (W, 3) m the wall displacements. Returns overlap (W, K) m
    (<= 0: no contact), unit normal from the wall to the sphere (W, K, 3) and the wall surface velocity
    at the contact points (W, K, 3) m/s, the kinds in :data:`WALL_KINDS` order."""
    outs, w0 = [], 0
    for name, kind in WALL_KINDS.items():
        n = kind.count(walls.kinds[name]) if name in walls.kinds else 0
        if n:
            sl = slice(w0, w0 + n)
            d, nrm, vel = kind.geometry(walls.kinds[name], offset[sl], x[sl], radius[sl])
            outs.append((d, nrm, jnp.broadcast_to(vel, nrm.shape)))
            w0 += n
    if not outs:
        K = x.shape[1]
        return jnp.zeros((0, K), x.dtype), jnp.zeros((0, K, 3), x.dtype), jnp.zeros((0, K, 3), x.dtype)
    return tuple(jnp.concatenate([o[k] for o in outs], 0) for k in range(3))


def wall_geometry(walls: Walls, offset, x, radius):
    """:func:`wall_geometry_rows` of every sphere with every wall: x (S, 3) m, radius (S,) m; returns
    overlap (W, S), normal (W, S, 3), surface velocity (W, S, 3)."""
    W = walls.n_walls
    xw = jnp.broadcast_to(x[None], (W,) + x.shape)
    rw = jnp.broadcast_to(radius[None], (W,) + radius.shape)
    return wall_geometry_rows(walls, offset, xw, rw)
