"""Contact laws (pure functions of pair geometry and parameters): Hertz-Mindlin no-slip normal
and tangential forces with history, and three rolling-resistance models.

Sign conventions: n is the unit normal from body i to body j (for a wall: from the sphere to the
wall); v_rel = v_i(c) - v_j(c) is the relative velocity of i at the contact point c; the approach
speed v_n = v_rel . n is positive when closing. All functions return the force/torque on i.

Normal (EDEM "Hertz-Mindlin (no slip)"): F_n = 4/3 E* sqrt(R*) d^(3/2) plus the dashpot
-2 sqrt(5/6) beta sqrt(S_n m*) v_n with S_n = 2 E* sqrt(R* d), beta = ln e / sqrt(ln^2 e + pi^2).
By default the total normal force is NOT clipped (the dashpot may pull briefly at the end of
unloading, as in EDEM/LIGGGHTS without ``limitForce``): then the rebound restitution equals e
(verified to 0.5 % for e = 0.2 ... 0.9); ``limit_normal=True`` clips it at zero, which raises the
effective restitution at low e (0.32 instead of 0.2).

Tangential (Mindlin no-slip): spring S_t = 8 G* sqrt(R* d) on the accumulated tangential
displacement xi (history, rotated into the current tangent plane with its length kept), dashpot
-2 sqrt(5/6) beta sqrt(S_t m*) v_t. Coulomb cap: the TOTAL tangential force (spring + dashpot) is
limited to mu max(F_n, 0) with F_n the total (elastic + damping) normal force; when the cap is
hit the contact slides, the dashpot is dropped and the spring is reset so that it alone carries
the capped force (xi = -F_t / S_t), as in LIGGGHTS' ``tangential history``.
"""
from __future__ import annotations

import math

import jax.numpy as jnp

from .._vec import dot3, norm3

SQ56 = 2.0 * math.sqrt(5.0 / 6.0)


def _norm(v):
    return norm3(v)


def _dot(a, b):
    return dot3(a, b)


def normal_force(delta, v_n, r_eff, m_eff, e_eff, beta, limit_normal=False):
    """Hertz normal force with restitution damping. Returns (F_n elastic, F_n total, S_n)."""
    d = jnp.maximum(delta, 0.0)
    sqrt_rd = jnp.sqrt(r_eff * d)
    fn_el = 4.0 / 3.0 * e_eff * sqrt_rd * d
    sn = 2.0 * e_eff * sqrt_rd
    fn = fn_el - SQ56 * beta * jnp.sqrt(sn * m_eff) * v_n
    if limit_normal:
        fn = jnp.maximum(fn, 0.0)
    return fn_el, fn, sn


def tangential_force(xi_old, n, v_t, delta, r_eff, m_eff, g_eff, beta, mu, fn, dt):
    """Mindlin tangential force with history and Coulomb cap. Returns (F_t on i, new xi)."""
    xi_p = xi_old - _dot(xi_old, n)[..., None] * n
    old_len, p_len = _norm(xi_old), _norm(xi_p)
    xi_p = xi_p * jnp.where(p_len > 0, old_len / jnp.where(p_len > 0, p_len, 1.0), 0.0)[..., None]
    xi = xi_p + v_t * dt
    st = 8.0 * g_eff * jnp.sqrt(r_eff * jnp.maximum(delta, 0.0))
    ft = -st[..., None] * xi + (SQ56 * beta * jnp.sqrt(st * m_eff))[..., None] * v_t
    ft_len = _norm(ft)
    cap = mu * jnp.maximum(fn, 0.0)
    slide = ft_len > cap
    scale = jnp.where(slide, cap / jnp.where(ft_len > 0, ft_len, 1.0), 1.0)
    ft = ft * scale[..., None]
    xi_slide = -ft / jnp.where(st > 0, st, 1.0)[..., None]
    xi = jnp.where(slide[..., None], xi_slide, xi)
    return ft, xi


def _unit_regularised(w, omega_reg):
    """w / max(|w|, omega_reg): the direction of w, shrinking linearly below omega_reg (rad/s)."""
    return w / jnp.maximum(_norm(w), omega_reg)[..., None]


def rolling_torque_edem(mu_r, fn, arm, omega, omega_reg):
    """EDEM constant directional torque on a body: -mu_r F_n R_i w_i/|w_i|.

    arm: distance (m) from the contact point to the body's COM (R_i; for a multi-sphere seed up to
    ~2.5 x the sphere radius); omega: the body's OWN angular velocity (rad/s); regularised below
    ``omega_reg``. Negative (pulling) total normal forces give no torque.
    """
    return -(mu_r * jnp.maximum(fn, 0.0) * arm)[..., None] * _unit_regularised(omega, omega_reg)


def rolling_torque_cdt(mu_r, fn_el, r_eff, omega_rel, omega_reg):
    """LIGGGHTS ``rolling_friction cdt``: torque on i = -mu_r F_n,el R* w_rel/|w_rel| (j gets minus),
    with w_rel = w_i - w_j, R* the effective radius and F_n,el the elastic normal force."""
    return -(mu_r * fn_el * r_eff)[..., None] * _unit_regularised(omega_rel, omega_reg)


def rolling_torque_epsd(m_old, n, omega_rel, kn, r_eff, mu_r, fn_el, dt):
    """Elastic-plastic spring-dashpot rolling resistance as LIGGGHTS ``epsd2`` (no rolling dashpot).

    A rolling spring torque M (history, torque on i) is incremented by -k_r w_roll dt with
    k_r = 2.25 k_n mu_r^2 R*^2 (k_n = F_n,el / d, the secant normal stiffness) and
    w_roll = w_rel minus its normal (twisting) part; |M| is capped at mu_r R* F_n,el (full
    mobilisation). Returns (torque on i, new M).
    """
    w_roll = omega_rel - _dot(omega_rel, n)[..., None] * n
    m_p = m_old - _dot(m_old, n)[..., None] * n
    kr = 2.25 * kn * mu_r**2 * r_eff**2
    m_new = m_p - kr[..., None] * w_roll * dt
    cap = mu_r * r_eff * fn_el
    ln = _norm(m_new)
    m_new = m_new * jnp.where(ln > cap, cap / jnp.where(ln > 0, ln, 1.0), 1.0)[..., None]
    return m_new, m_new


# ---------------------------------------------------------------------------------------------------
# rolling-resistance models: ONE registry, name -> function with one signature
# ---------------------------------------------------------------------------------------------------
# Every model takes (mu_r, fn, fn_el, kn, r_eff, arm_i, arm_j, w_i, w_j, n, hist, dt, omega_reg):
# rolling friction coefficient, total and elastic normal force (N), secant normal stiffness (N/m),
# effective radius (m), contact point minus COM of i and of j (m; arm_j None for a wall), angular
# velocities of i and j (rad/s; w_j None for a wall), unit normal i -> j, rolling history (torque),
# time step (s), regularisation speed (rad/s); and returns (torque on i, torque on j, new history).
# A new model is one function here and one line in ROLLING_REGISTRY.


def rolling_none(mu_r, fn, fn_el, kn, r_eff, arm_i, arm_j, w_i, w_j, n, hist, dt, omega_reg):
    """No rolling resistance: zero torques, history unchanged."""
    zero = jnp.zeros_like(w_i)
    return zero, zero, hist


def rolling_edem(mu_r, fn, fn_el, kn, r_eff, arm_i, arm_j, w_i, w_j, n, hist, dt, omega_reg):
    """EDEM constant directional torque on each body with its own w and arm (:func:`rolling_torque_edem`)."""
    ti = rolling_torque_edem(mu_r, fn, _norm(arm_i), w_i, omega_reg)
    tj = jnp.zeros_like(w_i) if arm_j is None else rolling_torque_edem(mu_r, fn, _norm(arm_j), w_j, omega_reg)
    return ti, tj, hist


def _omega_rel(w_i, w_j):
    return w_i if w_j is None else w_i - w_j


def rolling_cdt(mu_r, fn, fn_el, kn, r_eff, arm_i, arm_j, w_i, w_j, n, hist, dt, omega_reg):
    """LIGGGHTS ``rolling_friction cdt`` on the relative angular velocity (:func:`rolling_torque_cdt`)."""
    ti = rolling_torque_cdt(mu_r, fn_el, r_eff, _omega_rel(w_i, w_j), omega_reg)
    return ti, -ti, hist


def rolling_epsd(mu_r, fn, fn_el, kn, r_eff, arm_i, arm_j, w_i, w_j, n, hist, dt, omega_reg):
    """LIGGGHTS ``rolling_friction epsd2`` spring with history (:func:`rolling_torque_epsd`)."""
    ti, h = rolling_torque_epsd(hist, n, _omega_rel(w_i, w_j), kn, r_eff, mu_r, fn_el, dt)
    return ti, -ti, h


#: rolling-resistance models by name; ``jaxdem.simulation.ROLLING_MODELS`` and the CLI choices derive from it
ROLLING_REGISTRY = {
    "edem": rolling_edem,
    "cdt": rolling_cdt,
    "epsd": rolling_epsd,
    "none": rolling_none,
}
