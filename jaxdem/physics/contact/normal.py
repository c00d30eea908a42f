"""Normal contact models: ONE registry, name -> :class:`NormalModel` (force, energy, parameters).

To add a normal model, only this file needs to be edited (or :func:`register` called from anywhere, as
``tests/dem/test_dem_registry_example.py`` does): write its two functions and register them by name;
``Config(normal_model=name)`` then selects it for the pair and the wall contacts alike.

One signature for every model:

``force(c, p) -> NormalForce(elastic, total, stiffness)``
    ``c`` (:class:`~jaxdem.physics.contact.Contact`): overlap ``c.delta`` (K,) m (0 where not touching),
    approach speed ``c.v_n`` (K,) m/s (> 0 when closing), effective radius ``c.r_eff`` m and mass
    ``c.m_eff`` kg; ``p`` (:class:`~jaxdem.physics.contact.Interaction`): E* ``p.youngs_modulus`` Pa,
    damping ``p.beta``, the model's own parameters ``p.extra[name]``. Returns, each (K,):
    ``elastic`` the conservative part (N), ``total`` elastic + damping (N, pushing apart when > 0;
    ``Config.limit_normal_force`` clips it at 0 afterwards, for every model), ``stiffness`` the secant
    stiffness elastic / delta (N/m; the ``epsd`` rolling spring uses it).
``energy(delta, r_eff, p) -> (...)`` J
    The elastic energy stored at overlap ``delta`` (m, >= 0), same shapes as ``delta``
    (:func:`jaxdem.physics.forces.energies` sums it).

``parameters``: the model's parameters beyond :class:`~jaxdem.physics.materials.ContactPair`'s
(name -> default, None = required); ``Params.create`` takes them as ``<name>_pp`` / ``<name>_pw``.
"""
from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax.numpy as jnp

from ._registry import add_entry

SQ56 = 2.0 * math.sqrt(5.0 / 6.0)


class NormalForce(NamedTuple):
    """Normal force of K contacts (each (K,)): elastic (N), total (N) and secant stiffness (N/m)."""

    elastic: object
    total: object
    stiffness: object


class NormalModel(NamedTuple):
    """A registry entry: ``force(c, p)``, ``energy(delta, r_eff, p)`` and the declared parameters
    (tuple of (name, default) pairs)."""

    force: Callable
    energy: Callable
    parameters: tuple = ()


def hertz_law(delta, v_n, r_eff, m_eff, e_eff, beta):
    """EDEM Hertz-Mindlin (no slip) normal force: F_el = 4/3 E* sqrt(R*) d^(3/2) plus the dashpot
    -2 sqrt(5/6) beta sqrt(S_n m*) v_n with the tangent stiffness S_n = 2 E* sqrt(R* d).

    Parameters: delta overlap (m; negative values count as 0), v_n approach speed (m/s), r_eff R* (m),
    m_eff m* (kg), e_eff E* (Pa), beta (:func:`~jaxdem.physics.materials.damping_beta`, <= 0); any
    broadcastable shapes. Returns (F_el (N), F_total (N), S_n (N/m)), unclipped.
    """
    d = jnp.maximum(delta, 0.0)
    sqrt_rd = jnp.sqrt(r_eff * d)
    fn_el = 4.0 / 3.0 * e_eff * sqrt_rd * d
    sn = 2.0 * e_eff * sqrt_rd
    fn = fn_el - SQ56 * beta * jnp.sqrt(sn * m_eff) * v_n
    return fn_el, fn, sn


def secant_stiffness(fn_el, delta):
    """k_n = F_el / delta (N/m) where delta > 0, else F_el (i.e. 0 for a model with F_el(0) = 0)."""
    return fn_el / jnp.where(delta > 0, delta, 1.0)


def hertz(c, p) -> NormalForce:
    """The ``hertz`` model: :func:`hertz_law` on the contacts ``c`` with E* and beta of ``p``."""
    fn_el, fn, _ = hertz_law(c.delta, c.v_n, c.r_eff, c.m_eff, p.youngs_modulus, p.beta)
    return NormalForce(fn_el, fn, secant_stiffness(fn_el, c.delta))


def hertz_energy(delta, r_eff, p):
    """Hertz elastic energy 8/15 E* sqrt(R*) d^(5/2) (J) at overlap delta >= 0 (m)."""
    return 8.0 / 15.0 * p.youngs_modulus * jnp.sqrt(r_eff) * delta**2.5


#: normal models by name; ``Config.normal_model`` is checked against it
NORMAL_REGISTRY: dict = {}


def register(name: str, force: Callable, energy: Callable, parameters: dict | None = None,
             replace: bool = False) -> NormalModel:
    """Register the normal model ``name`` (see the module docstring for the signatures); returns the entry.

    ``parameters``: name -> default (None = required) of the model's own parameters. An existing name
    is refused unless ``replace``.
    """
    entry = NormalModel(force, energy, tuple((parameters or {}).items()))
    return add_entry(NORMAL_REGISTRY, "normal", name, entry, replace)


register("hertz", hertz, hertz_energy)
