"""Materials, contact-pair parameters, equivalent (effective) properties and the Rayleigh time step.

SI units throughout: density kg/m^3, Young's modulus Pa, lengths m, masses kg.
Every parameter may carry a leading batch axis (one value per simulation copy); validation
runs on concrete values (when a pytree is built outside ``jit``) and names the bad value.
"""
from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from ._pytree import as_numpy, batched, is_concrete, pytree_dataclass


def _check(name, value, ok, allowed):
    if not is_concrete(value):
        return
    v = as_numpy(value)
    if not np.all(np.isfinite(v)) or not np.all(ok(v)):
        bad = v[~(np.isfinite(v) & ok(v))] if v.ndim else v
        raise ValueError(f"{name}={float(np.ravel(bad)[0])!r} is out of range: allowed {allowed}")


@pytree_dataclass
class Material:
    """Bulk material of a particle or a wall.

    density: kg/m^3 (> 0); youngs_modulus: Pa (> 0); poisson_ratio: (-1, 0.5).
    """

    density: object = batched(0)
    youngs_modulus: object = batched(0)
    poisson_ratio: object = batched(0)

    def __post_init__(self):
        _check("density", self.density, lambda v: v > 0, "> 0 kg/m^3")
        _check("youngs_modulus", self.youngs_modulus, lambda v: v > 0, "> 0 Pa")
        _check("poisson_ratio", self.poisson_ratio, lambda v: (v > -1) & (v < 0.5), "(-1, 0.5)")

    @property
    def shear_modulus(self):
        """G = E / (2 (1 + nu)), Pa."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @classmethod
    def steel(cls):
        """Structural steel as commonly used in EDEM: 7850 kg/m^3, E = 2.0e11 Pa, nu = 0.3."""
        return cls(density=7850.0, youngs_modulus=2.0e11, poisson_ratio=0.3)


@pytree_dataclass
class ContactPair:
    """Interaction parameters of a material pair (seed-seed or seed-steel).

    restitution: (0, 1]; friction (static, Coulomb): >= 0; rolling_friction (dimensionless
    coefficient mu_r of the rolling-resistance model): >= 0; extra: the parameters that registered
    contact models declare beyond these (name -> value, see :mod:`jaxdem.physics.contact`).
    """

    restitution: object = batched(0)
    friction: object = batched(0)
    rolling_friction: object = batched(0)
    extra: dict = batched(0, default_factory=dict)

    #: the parameters every contact model gets (``Params.create`` takes them as ``<name>_pp``, ``<name>_pw``)
    FIELDS = ("restitution", "friction", "rolling_friction")

    def __post_init__(self):
        _check("restitution", self.restitution, lambda v: (v > 0) & (v <= 1), "(0, 1]")
        _check("friction", self.friction, lambda v: v >= 0, ">= 0")
        _check("rolling_friction", self.rolling_friction, lambda v: v >= 0, ">= 0")


def effective_youngs_modulus(a: Material, b: Material):
    """E* with 1/E* = (1 - nu_a^2)/E_a + (1 - nu_b^2)/E_b (Pa)."""
    return 1.0 / ((1 - a.poisson_ratio**2) / a.youngs_modulus + (1 - b.poisson_ratio**2) / b.youngs_modulus)


def effective_shear_modulus(a: Material, b: Material):
    """G* with 1/G* = (2 - nu_a)/G_a + (2 - nu_b)/G_b (Pa), as in Hertz-Mindlin (EDEM, LIGGGHTS)."""
    return 1.0 / ((2 - a.poisson_ratio) / a.shear_modulus + (2 - b.poisson_ratio) / b.shear_modulus)


def effective_radius(r_a, r_b=None):
    """R* = r_a r_b / (r_a + r_b); ``r_b=None`` means a flat wall (R* = r_a)."""
    if r_b is None:
        return r_a
    return r_a * r_b / (r_a + r_b)


def effective_mass(m_a, m_b=None):
    """m* = m_a m_b / (m_a + m_b); ``m_b=None`` means a wall of infinite mass (m* = m_a)."""
    if m_b is None:
        return m_a
    return m_a * m_b / (m_a + m_b)


def damping_beta(restitution):
    """beta = ln e / sqrt(ln^2 e + pi^2) (<= 0; 0 for e = 1)."""
    le = jnp.log(restitution)
    return le / jnp.sqrt(le * le + math.pi**2)


def rayleigh_time_step(material: Material, radius, fraction: float = 1.0):
    """Rayleigh time step pi R sqrt(rho/G) / (0.1631 nu + 0.8766) (s), times ``fraction``.

    ``radius`` is the smallest sphere radius (m). Works elementwise over batched parameters;
    use ``np.min`` of the result for a batch.
    """
    if not 0 < fraction <= 1:
        raise ValueError(f"fraction={fraction!r} is out of range: allowed (0, 1]")
    rho = np.asarray(material.density, dtype=float)
    g = np.asarray(material.shear_modulus, dtype=float)
    nu = np.asarray(material.poisson_ratio, dtype=float)
    return fraction * math.pi * np.asarray(radius, dtype=float) * np.sqrt(rho / g) / (0.1631 * nu + 0.8766)
