"""Helpers for the jaxdem physics tests (a uniquely named module: several test areas have a
conftest.py, so tests must not import from ``conftest``)."""
import numpy as np

from jaxdem.physics.shapes import sphere
from jaxdem.simulation import Params
from jaxdem.physics.state import Bodies
from jaxdem.physics.walls import make_walls


def params(walls=None, gravity=(0.0, 0.0, 0.0), **kw):
    base = dict(density=1000.0, youngs_modulus=1e7, poisson_ratio=0.3, restitution_pp=0.5, friction_pp=0.0,
                rolling_friction_pp=0.0, restitution_pw=0.5, friction_pw=0.0, rolling_friction_pw=0.0)
    base.update(kw)
    return Params.create(walls=walls if walls is not None else make_walls(), gravity=gravity, **base)


def spheres(n, radius=1e-3):
    return Bodies.from_templates(sphere(radius), n=n)


def box(half=5e-3):
    return ((-half,) * 3, (half,) * 3)


__all__ = ["params", "spheres", "box", "np"]
