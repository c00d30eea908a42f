"""Assembly of the total force and torque on every body of ONE copy (no batch axis): sphere-sphere
contacts from the neighbour list, sphere-wall contacts, rolling resistance and gravity.

Both kernels (:func:`pair_contacts`, :func:`wall_contacts`) gather the packed sphere rows of their
contacts, build the contact geometry and run the ONE contact pipeline of :mod:`jaxdem.physics.contact`
(normal -> tangential -> rolling, the models named by the ``Config``). Multi-sphere bodies: each pair of
touching spheres of different bodies is one contact with the contact point in the middle of the
overlap; its force acts on both bodies at that point (torque (c - X) x F). Reductions from pairs to
bodies use ``segment_sum``.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from . import contact, native
from .integrate import angular_velocity, sphere_positions
from .walls import wall_geometry, wall_geometry_rows

__all__ = ["sphere_positions", "pair_contacts", "pair_contacts_from_rows", "wall_contacts", "compute_forces",
           "energies", "contact_blocks", "contact_block_size"]


def _sphere_table(state, xs, bodies, params):
    """The packed sphere table (S, 15) of one copy (:data:`jaxdem.physics.contact.TABLE_COLUMNS`) at
    sphere centres ``xs`` (S, 3) m. ONE row gather per pair end (XLA's CPU gathers cost per index)."""
    mass = params.particle.density * bodies.volume
    inertia = params.particle.density * bodies.inertia
    omega = angular_velocity(state.quat, state.angmom, inertia)
    sb = bodies.sphere_body
    return contact.sphere_table(xs, state.pos[sb], state.vel[sb], omega[sb], bodies.sphere_radius, mass[sb], sb)


def pair_contacts(cfg, table, i, j, valid, hist_t, hist_r, params, dt):
    """Sphere-sphere contacts of listed pairs (i, j) (K,) with ``valid`` (K,) bool.

    Parameters: ``table`` (S, 15) the packed sphere table; hist_t, hist_r (K, 3) the pairs' tangential
    and rolling histories; ``params`` the copy's Params (``particle``, ``pp``); dt (s).
    Returns rows (2K, 6) = force (N) | torque (N m) on the body of each pair end, their body indices
    (2K,), and the new histories (K, 3) (zero where the spheres do not touch).
    """
    return pair_contacts_from_rows(cfg, table[i], table[j], valid, hist_t, hist_r, params, dt)


def pair_contacts_from_rows(cfg, rows_i, rows_j, valid, hist_t, hist_r, params, dt):
    """:func:`pair_contacts` of the pair ends' table rows ``rows_i``, ``rows_j`` (K, 15), already gathered
    (``benchmarks/force_kernel_parts.py`` feeds contiguous rows to time the kernel without its gathers)."""
    ei, ej = contact.table_end(rows_i), contact.table_end(rows_j)
    c = contact.pair_contact(ei, ej, valid)
    models = contact.models_of(cfg)
    p = contact.interaction(params.particle, params.particle, params.pp, models)
    out = contact.contact_forces(cfg, models, c, p, hist_t, hist_r, dt)
    bi, bj = ei.body.astype(jnp.int32), ej.body.astype(jnp.int32)
    # both pair ends in ONE reduction (two scatters made XLA duplicate the whole kernel per consumer)
    rows = jnp.concatenate([jnp.concatenate([out.f_i, out.t_i], 1), jnp.concatenate([-out.f_i, out.t_j], 1)], 0)
    return rows, jnp.concatenate([bi, bj]), out.hist_t, out.hist_r


def wall_contacts(cfg, table, idx, h_t, h_r, state, params, dt):
    """Sphere-wall contacts of each wall's listed spheres ``idx`` (W, K) (padding = S).

    Parameters: ``table`` (S, 15); h_t, h_r (W, K, 3) the entries' histories; ``state`` (its
    ``wall_offset``); ``params`` (``particle``, ``wall``, ``pw``, ``walls``); dt (s).
    Returns rows (W K, 6) force | torque, body indices (W K,), the new wall histories (W, K, 3) and
    the mask of listed entries (W, K)."""
    S = table.shape[0]
    W, K = idx.shape
    listed = idx < S
    e = contact.table_end(table[jnp.minimum(idx, S - 1)])  # (W, K, 15): one row gather per entry
    delta, normal, velocity = wall_geometry_rows(params.walls, state.wall_offset, e.x, e.r)
    c = contact.wall_contact(e, delta, normal, velocity, listed)
    models = contact.models_of(cfg)
    p = contact.interaction(params.particle, params.wall, params.pw, models)
    out = contact.contact_forces(cfg, models, c, p, h_t, h_r, dt)
    rows = jnp.concatenate([out.f_i, out.t_i], -1).reshape(W * K, 6)
    return rows, e.body.astype(jnp.int32).reshape(W * K), out.hist_t, out.hist_r, listed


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


def _native_pairs(cfg, table, i, j, n, hist_t, hist_r, params, dt, N):
    """The first ``n`` pairs (i, j) by the native CPU kernel (:mod:`jaxdem.physics.native`): (ft_b (N, 6),
    hist_t, hist_r)."""
    p = contact.interaction(params.particle, params.particle, params.pp, contact.models_of(cfg))
    return native.pair_forces(cfg, table, i, j, n, hist_t, hist_r, p, dt, N)


def _native(cfg) -> bool:
    """Whether the pair contacts run on the native kernel (``cfg.force_kernel``; 'auto' resolved here if
    ``Simulation.create`` did not)."""
    if cfg.force_kernel == "auto":
        return native.resolve_force_kernel("auto", cfg) == "native"
    return cfg.force_kernel == "native"


def _dense_contacts(cfg, state, table, params, dt, N, blocks=None):
    """All listed slots at once (``cfg.contact_skin == 0``): every pair and wall slot costs a kernel
    evaluation, used or not."""
    nbr = state.nbr
    P = nbr.i.shape[0]
    n = jnp.minimum(nbr.n_pairs, P)
    if _native(cfg):
        ft_b, hist_t, hist_r = _native_pairs(cfg, table, nbr.i, nbr.j, n, state.hist_t, state.hist_r, params, dt, N)
    else:
        valid = jnp.arange(P) < n
        rows, seg, hist_t, hist_r = pair_contacts(cfg, table, nbr.i, nbr.j, valid, state.hist_t, state.hist_r,
                                                  params, dt)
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

    if _native(cfg):  # one call over the near pairs instead of the blocked loop
        ft_b, hist_t, hist_r = _native_pairs(cfg, table, nbr.ci, nbr.cj, n_c, state.hist_t, state.hist_r, params,
                                             dt, N)
    else:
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


def _elastic_energy(cfg, state, xs, bodies, params):
    """Elastic normal energy (J) of one copy: the normal model's ``energy`` summed over the listed pairs
    and (if any) every sphere-wall overlap, at sphere centres xs (S, 3) m."""
    models = contact.models_of(cfg)
    rad = bodies.sphere_radius
    nbr = state.nbr
    P = nbr.i.shape[0]
    valid = jnp.arange(P) < jnp.minimum(nbr.n_pairs, P)
    d = xs[nbr.j] - xs[nbr.i]
    delta = jnp.where(valid, rad[nbr.i] + rad[nbr.j] - jnp.linalg.norm(d, axis=-1), 0.0)
    delta = jnp.maximum(delta, 0.0)
    r_eff = rad[nbr.i] * rad[nbr.j] / (rad[nbr.i] + rad[nbr.j])
    p_pp = contact.interaction(params.particle, params.particle, params.pp, models)
    eel = jnp.sum(models.normal.energy(delta, r_eff, p_pp))
    if state.wall_hist_t.shape[0]:
        wd, _, _ = wall_geometry(params.walls, state.wall_offset, xs, rad)
        wd = jnp.maximum(wd, 0.0)
        p_pw = contact.interaction(params.particle, params.wall, params.pw, models)
        eel = eel + jnp.sum(models.normal.energy(wd, rad[None], p_pw))
    return eel


def energies(cfg, state, bodies, params):
    """Energies of one copy (J): dict with kinetic_translational, kinetic_rotational, gravitational
    (-sum m g.x) and elastic_normal (the ``energy`` of the configured normal model, e.g. Hertz
    8/15 E* sqrt(R*) d^(5/2), over the pairs and the walls)."""
    mass = params.particle.density * bodies.volume
    inertia = params.particle.density * bodies.inertia
    omega = angular_velocity(state.quat, state.angmom, inertia)
    ekt = 0.5 * jnp.sum(mass * jnp.sum(state.vel**2, -1))
    ekr = 0.5 * jnp.sum(state.angmom * omega)
    eg = -jnp.sum(mass * (state.pos @ params.gravity))
    xs = sphere_positions(state.pos, state.quat, bodies)
    eel = _elastic_energy(cfg, state, xs, bodies, params)
    return dict(kinetic_translational=ekt, kinetic_rotational=ekr, gravitational=eg, elastic_normal=eel)
