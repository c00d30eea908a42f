"""Assembly of the total force and torque on every body of ONE copy (no batch axis): sphere-sphere
contacts from the neighbour list, sphere-wall contacts, rolling resistance and gravity.

Multi-sphere bodies: each pair of touching spheres of different bodies is one contact with the
contact point in the middle of the overlap, c = x_i + (r_i - d/2) n; its force acts on both
bodies at c (torque (c - X) x F); the effective mass is that of the two BODIES, the effective
radius that of the two SPHERES. Reductions from pairs to bodies use ``segment_sum``.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from . import contact
from ._vec import dot3, norm3
from .integrate import angular_velocity, rotate
from .materials import damping_beta, effective_shear_modulus, effective_youngs_modulus
from .walls import wall_geometry, wall_geometry_rows


def sphere_positions(pos, quat, bodies):
    """World centres (S, 3) of all spheres."""
    b = bodies.sphere_body
    return pos[b] + rotate(quat[b], bodies.sphere_offset)


def _cross(a, b):
    return jnp.cross(a, b)


def _rolling(cfg, mu_r, fn, fn_el, sn_sec, r_eff, arm_i, arm_j, w_i, w_j, n, hist_r, dt):
    """Rolling torques (on i, on j) and the new rolling history for a set of contacts: the model
    ``cfg.rolling_model`` of :data:`jaxdem.physics.contact.ROLLING_REGISTRY` (``arm_j``/``w_j`` None for walls)."""
    model = contact.ROLLING_REGISTRY[cfg.rolling_model]
    return model(mu_r, fn, fn_el, sn_sec, r_eff, arm_i, arm_j, w_i, w_j, n, hist_r, dt, cfg.rolling_omega_reg)


def _sphere_table(state, xs, bodies, params):
    """One packed row per sphere (S, 15): centre, body COM, body velocity, body angular velocity,
    radius, body mass, body index. ONE row gather per pair end (XLA's CPU gathers cost per index)."""
    mass = params.particle.density * bodies.volume
    inertia = params.particle.density * bodies.inertia
    omega = angular_velocity(state.quat, state.angmom, inertia)
    sb = bodies.sphere_body
    return jnp.concatenate([xs, state.pos[sb], state.vel[sb], omega[sb], bodies.sphere_radius[:, None],
                            mass[sb][:, None], sb[:, None].astype(xs.dtype)], axis=1)


def pair_contacts(cfg, table, i, j, valid, hist_t, hist_r, params, dt):
    """Hertz-Mindlin no-slip contacts of listed sphere pairs (i, j) (K,) with ``valid`` (K,) bool.

    Returns rows (2K, 6) = force | torque on the body of each pair end, their body indices (2K,),
    and the new tangential / rolling histories (K, 3) (zero where the spheres do not touch).
    """
    dtype = table.dtype
    ti, tj = table[i], table[j]
    xi_, xj_ = ti[:, 0:3], tj[:, 0:3]
    d = xj_ - xi_
    dist = jnp.sqrt(jnp.maximum(dot3(d, d), jnp.asarray(1e-36, dtype)))
    n = d / dist[:, None]
    ri, rj = ti[:, 12], tj[:, 12]
    delta = ri + rj - dist
    touch = valid & (delta > 0)
    delta = jnp.where(touch, delta, 0.0)
    c = xi_ + n * (ri - 0.5 * delta)[:, None]
    arm_i = c - ti[:, 3:6]
    arm_j = c - tj[:, 3:6]
    w_i, w_j = ti[:, 9:12], tj[:, 9:12]
    v_rel = (ti[:, 6:9] + _cross(w_i, arm_i)) - (tj[:, 6:9] + _cross(w_j, arm_j))
    v_n = dot3(v_rel, n)
    v_t = v_rel - v_n[:, None] * n
    r_eff = ri * rj / (ri + rj)
    mi, mj = ti[:, 13], tj[:, 13]
    m_eff = mi * mj / (mi + mj)
    e_pp = effective_youngs_modulus(params.particle, params.particle)
    g_pp = effective_shear_modulus(params.particle, params.particle)
    beta_pp = damping_beta(params.pp.restitution)
    fn_el, fn, _ = contact.normal_force(delta, v_n, r_eff, m_eff, e_pp, beta_pp, cfg.limit_normal_force)
    ft, xi = contact.tangential_force(hist_t, n, v_t, delta, r_eff, m_eff, g_pp, beta_pp,
                                      params.pp.friction, fn, dt)
    kn_sec = fn_el / jnp.where(delta > 0, delta, 1.0)
    tr_i, tr_j, hr = _rolling(cfg, params.pp.rolling_friction, fn, fn_el, kn_sec, r_eff, arm_i, arm_j,
                              w_i, w_j, n, hist_r, dt)
    m1 = touch[:, None]
    f_i = jnp.where(m1, -fn[:, None] * n + ft, 0.0)
    t_i = jnp.where(m1, _cross(arm_i, f_i) + tr_i, 0.0)
    t_j = jnp.where(m1, _cross(arm_j, -f_i) + tr_j, 0.0)
    bi, bj = ti[:, 14].astype(jnp.int32), tj[:, 14].astype(jnp.int32)
    # both pair ends in ONE reduction (two scatters made XLA duplicate the whole kernel per consumer)
    rows = jnp.concatenate([jnp.concatenate([f_i, t_i], 1), jnp.concatenate([-f_i, t_j], 1)], 0)
    return rows, jnp.concatenate([bi, bj]), jnp.where(m1, xi, 0.0), jnp.where(m1, hr, 0.0)


def wall_contacts(cfg, table, idx, h_t, h_r, state, params, dt):
    """Sphere-wall contacts of each wall's listed spheres ``idx`` (W, K) (padding = S).

    Returns rows (W K, 6) force | torque, body indices (W K,), the new wall histories (W, K, 3) and
    the mask of listed entries (W, K)."""
    S = table.shape[0]
    W, K = idx.shape
    listed = idx < S
    tw = table[jnp.minimum(idx, S - 1)]  # (W, K, 15): one row gather per entry
    xw, rw, mw = tw[..., 0:3], tw[..., 12], tw[..., 13]
    wd, wn, wv = wall_geometry_rows(params.walls, state.plane_offset, state.cylinder_offset, xw, rw)
    wtouch = listed & (wd > 0)
    wd = jnp.where(wtouch, wd, 0.0)
    nij = -wn  # from sphere to wall
    cw = xw + nij * (rw - 0.5 * wd)[..., None]
    arm = cw - tw[..., 3:6]
    om_w = tw[..., 9:12]
    vrel = tw[..., 6:9] + _cross(om_w, arm) - wv
    vn = dot3(vrel, nij)
    vt = vrel - vn[..., None] * nij
    e_pw = effective_youngs_modulus(params.particle, params.wall)
    g_pw = effective_shear_modulus(params.particle, params.wall)
    beta_pw = damping_beta(params.pw.restitution)
    wfn_el, wfn, _ = contact.normal_force(wd, vn, rw, mw, e_pw, beta_pw, cfg.limit_normal_force)
    wft, wxi = contact.tangential_force(h_t, nij, vt, wd, rw, mw, g_pw, beta_pw, params.pw.friction, wfn, dt)
    wkn = wfn_el / jnp.where(wd > 0, wd, 1.0)
    wtr, _, whr = _rolling(cfg, params.pw.rolling_friction, wfn, wfn_el, wkn, rw, arm, None,
                           om_w, None, nij, h_r, dt)
    mw1 = wtouch[..., None]
    wf = jnp.where(mw1, -wfn[..., None] * nij + wft, 0.0)
    wt = jnp.where(mw1, _cross(arm, wf) + wtr, 0.0)
    bw = tw[..., 14].astype(jnp.int32)
    rows = jnp.concatenate([wf, wt], -1).reshape(W * K, 6)
    return rows, bw.reshape(W * K), jnp.where(mw1, wxi, 0.0), jnp.where(mw1, whr, 0.0), listed


def contact_block_size(cfg, n):
    """Entries per kernel block for a list of ``n`` slots (at least 1, at most ``n``)."""
    return int(max(min(cfg.contact_block, n), 1))


def _wall_forces(cfg, state, table, params, dt, N, ft_b, n_blocks, blk):
    """Add the sphere-wall contacts of the first ``n_blocks`` blocks of ``blk`` columns of each wall's
    list to ``ft_b``; returns (ft_b, wall_hist_t, wall_hist_r) (the wall histories stay per sphere)."""
    wall_hist_t, wall_hist_r = state.wall_hist_t, state.wall_hist_r
    if not wall_hist_t.shape[0]:
        return ft_b, wall_hist_t, wall_hist_r
    S = table.shape[0]
    W, K = state.nbr.wall_idx.shape
    idx_all = jnp.pad(state.nbr.wall_idx, ((0, 0), (0, (-K) % blk)), constant_values=S)
    rw_ = jnp.broadcast_to(jnp.arange(W, dtype=jnp.int32)[:, None], (W, blk))

    def wall_block(k, carry):
        ft_b, wht, whr = carry
        idx = jax.lax.dynamic_slice(idx_all, (jnp.int32(0), (k * blk).astype(jnp.int32)), (W, blk))
        idc = jnp.minimum(idx, S - 1)
        rows, seg, wht_new, whr_new, _ = wall_contacts(cfg, table, idx, wht[rw_, idc], whr[rw_, idc],
                                                       state, params, dt)
        return (ft_b + jax.ops.segment_sum(rows, seg, N), wht.at[rw_, idx].set(wht_new, mode="drop"),
                whr.at[rw_, idx].set(whr_new, mode="drop"))

    return jax.lax.fori_loop(0, n_blocks, wall_block, (ft_b, wall_hist_t, wall_hist_r))


def _dense_contacts(cfg, state, table, params, dt, N, blocks=None):
    """All listed slots at once (``cfg.contact_skin == 0``): every pair and wall slot costs a kernel
    evaluation, used or not."""
    nbr = state.nbr
    P = nbr.i.shape[0]
    valid = jnp.arange(P) < jnp.minimum(nbr.n_pairs, P)
    rows, seg, hist_t, hist_r = pair_contacts(cfg, table, nbr.i, nbr.j, valid, state.hist_t, state.hist_r, params, dt)
    ft_b = jax.ops.segment_sum(rows, seg, N)
    K = nbr.wall_idx.shape[-1]
    ft_b, wall_hist_t, wall_hist_r = _wall_forces(cfg, state, table, params, dt, N, ft_b, 1, max(K, 1))
    return ft_b, hist_t, hist_r, wall_hist_t, wall_hist_r


def contact_blocks(cfg, nbr):
    """Trip counts (pair blocks, wall blocks) of the near-contact kernel for a neighbour list ``nbr``
    (a batch axis allowed: then the largest over the batch, so a vmapped loop has ONE trip count and
    no per-copy masking of its carry)."""
    P = nbr.i.shape[-1]
    blk = contact_block_size(cfg, P)
    n_c = jnp.max(jnp.minimum(nbr.n_c, P))
    K = nbr.wall_idx.shape[-1]
    wblk = contact_block_size(cfg, K)
    n_w = jnp.max(jnp.minimum(nbr.wall_n, K)) if nbr.wall_n.size else jnp.int32(0)
    return ((n_c + blk - 1) // blk).astype(jnp.int32), ((n_w + wblk - 1) // wblk).astype(jnp.int32)


def _blocked_contacts(cfg, state, table, params, dt, N, blocks=None):
    """Only the near pairs and wall entries of the contact list (``cfg.contact_skin > 0``), in blocks
    of ``cfg.contact_block`` entries: the number of kernel evaluations follows the number of near
    contacts (a dynamic trip count, ``blocks`` = :func:`contact_blocks`), not the capacity of the
    Verlet list. The near pairs (``nbr.ci``, ``nbr.cj``) and their histories are stored in near order,
    so a block reads and writes contiguous slices (no per-pair gather or scatter of the history)."""
    n_blocks, n_wblocks = contact_blocks(cfg, state.nbr) if blocks is None else blocks
    nbr = state.nbr
    P = nbr.i.shape[0]
    blk = contact_block_size(cfg, P)
    lane = jnp.arange(blk, dtype=jnp.int32)
    n_c = jnp.minimum(nbr.n_c, P)

    def pair_block(k, carry):
        ft_b, ht, hr = carry
        o = (k * blk).astype(jnp.int32)
        sl = lambda a: jax.lax.dynamic_slice_in_dim(a, o, blk)
        rows, seg, ht_new, hr_new = pair_contacts(cfg, table, sl(nbr.ci), sl(nbr.cj), (o + lane) < n_c,
                                                  sl(ht), sl(hr), params, dt)
        return (ft_b + jax.ops.segment_sum(rows, seg, N), jax.lax.dynamic_update_slice_in_dim(ht, ht_new, o, 0),
                jax.lax.dynamic_update_slice_in_dim(hr, hr_new, o, 0))

    ft0 = jnp.zeros((N, 6), table.dtype)
    ft_b, hist_t, hist_r = jax.lax.fori_loop(0, n_blocks, pair_block, (ft0, state.hist_t, state.hist_r))
    ft_b, wall_hist_t, wall_hist_r = _wall_forces(cfg, state, table, params, dt, N, ft_b, n_wblocks,
                                                  contact_block_size(cfg, nbr.wall_idx.shape[-1]))
    return ft_b, hist_t, hist_r, wall_hist_t, wall_hist_r


def compute_forces(cfg, state, xs, bodies, params, dt=None, blocks=None):
    """Forces, torques (N, 3) and new histories for one copy at sphere centres ``xs`` (S, 3).

    ``dt`` (s, may be traced; default ``cfg.dt``) is the increment of the history springs.
    Returns (force, torque, hist_t, hist_r, wall_hist_t, wall_hist_r). With ``cfg.contact_skin > 0``
    only the entries of the near-contact list are evaluated (see :mod:`jaxdem.physics.neighbors`), in
    ``blocks`` = (pair blocks, wall blocks) iterations (default: from this copy's list).
    """
    dt = cfg.dt if dt is None else dt
    dtype = xs.dtype
    N = state.pos.shape[0]
    table = _sphere_table(state, xs, bodies, params)
    contacts = _blocked_contacts if cfg.contact_skin > 0 else _dense_contacts
    ft_b, hist_t, hist_r, wall_hist_t, wall_hist_r = contacts(cfg, state, table, params, dt, N, blocks)
    mass = params.particle.density * bodies.volume
    force = ft_b[:, :3] + mass[:, None] * params.gravity[None, :]
    return force.astype(dtype), ft_b[:, 3:].astype(dtype), hist_t, hist_r, wall_hist_t, wall_hist_r


def energies(cfg, state, bodies, params):
    """Energies of one copy (J): dict with kinetic_translational, kinetic_rotational, gravitational
    (-sum m g.x), elastic_normal (Hertz 8/15 E* sqrt(R*) d^(5/2), pairs and walls)."""
    mass = params.particle.density * bodies.volume
    inertia = params.particle.density * bodies.inertia
    omega = angular_velocity(state.quat, state.angmom, inertia)
    ekt = 0.5 * jnp.sum(mass * jnp.sum(state.vel**2, -1))
    ekr = 0.5 * jnp.sum(state.angmom * omega)
    eg = -jnp.sum(mass * (state.pos @ params.gravity))
    xs = sphere_positions(state.pos, state.quat, bodies)
    rad = bodies.sphere_radius
    nbr = state.nbr
    P = nbr.i.shape[0]
    valid = jnp.arange(P) < jnp.minimum(nbr.n_pairs, P)
    d = xs[nbr.j] - xs[nbr.i]
    delta = jnp.where(valid, rad[nbr.i] + rad[nbr.j] - jnp.linalg.norm(d, axis=-1), 0.0)
    delta = jnp.maximum(delta, 0.0)
    r_eff = rad[nbr.i] * rad[nbr.j] / (rad[nbr.i] + rad[nbr.j])
    e_pp = effective_youngs_modulus(params.particle, params.particle)
    eel = jnp.sum(8.0 / 15.0 * e_pp * jnp.sqrt(r_eff) * delta**2.5)
    if state.wall_hist_t.shape[0]:
        wd, _, _ = wall_geometry(params.walls, state.plane_offset, state.cylinder_offset, xs, rad)
        wd = jnp.maximum(wd, 0.0)
        e_pw = effective_youngs_modulus(params.particle, params.wall)
        eel = eel + jnp.sum(8.0 / 15.0 * e_pw * jnp.sqrt(rad[None]) * wd**2.5)
    return dict(kinetic_translational=ekt, kinetic_rotational=ekr, gravitational=eg, elastic_normal=eel)
