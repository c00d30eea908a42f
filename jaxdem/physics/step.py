"""The pure time step: per-copy kick / drift / force functions and the list maintenance, ``vmap``-ed over
the batch by :func:`batched_step`, EXCEPT the neighbour-list rebuild decision: one decision for the
whole batch (a ``while_loop`` of 0 or 1 trips), taken when the largest sphere displacement over all copies
exceeds skin / 2 (so a batch does not rebuild every copy every step, which a per-copy ``cond`` under
``vmap`` would do).

``cfg`` is a :class:`jaxdem.simulation.Config` (static), ``params`` a :class:`jaxdem.simulation.Params`
(traced), ``state`` a :class:`~jaxdem.physics.state.State`, ``bodies`` a
:class:`~jaxdem.physics.state.Bodies`; the per-copy functions see no batch axis.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from . import native
from .forces import _native, compute_forces, contact_block_size, contact_blocks
from .integrate import drift, kick, sphere_positions
from .neighbors import (body_radii, build_pairs, build_pairs_by_body, build_wall_lists, contact_list, pair_keys,
                        remap_history)

__all__ = ["batched_step", "kick_drift", "force_kick", "rebuild", "refresh_contacts",
           "near_length", "resize_pairs", "verlet_history"]


def rebuild(cfg, state, xs, bodies, params):
    """Verlet rebuild of one copy at sphere centres xs (S, 3) m: new half list (histories carried by pair
    key), then the near-contact list (``cfg.contact_skin > 0``) or the wall lists (skin)."""
    S = xs.shape[0]
    nbr = state.nbr
    i, j, n_pairs, max_cell, n_bp = _verlet_pairs(cfg, state, xs, bodies)
    sentinel = S * S
    old = pair_keys(nbr.i, nbr.j, nbr.n_pairs, S)
    new = pair_keys(i, j, n_pairs, S)
    near = cfg.contact_skin > 0
    ht, hr = verlet_history(state) if near else (state.hist_t, state.hist_r)
    hist_t, hist_r = remap_history(old, new, sentinel, ht, hr)
    overflow = (nbr.overflow | (n_pairs > cfg.pair_capacity) | (max_cell > cfg.max_per_cell)
                | (n_bp > cfg.body_pair_capacity))
    nbr = nbr.replace(i=i, j=j, n_pairs=n_pairs, max_cell=max_cell, overflow=overflow, x_ref=xs,
                      n_builds=nbr.n_builds + 1, n_body_pairs=n_bp)
    if near:
        return _select_near(cfg, state.replace(nbr=nbr), xs, bodies, params, hist_t, hist_r)
    state = state.replace(nbr=nbr, hist_t=hist_t, hist_r=hist_r)
    return _wall_lists(cfg, state, xs, bodies, params, cfg.skin)


def _native_lists(cfg) -> bool:
    """Whether the list builds run native: with the native pair kernel (the same lists, so the same bits)."""
    return _native(cfg)


def _verlet_pairs(cfg, state, xs, bodies):
    """The Verlet half list of one copy by ``cfg.broad_phase``: (i, j, n_pairs, max_cell, n_body_pairs); with the
    native kernel (CPU) the native search builds the same sorted list (its own grid: max_cell and n_body_pairs 0,
    nothing but the pair capacity to overflow)."""
    if _native_lists(cfg):
        i, j, n = native.verlet_pairs(xs, bodies.sphere_radius, bodies.sphere_body, cfg.skin, cfg.pair_capacity)
        return i, j, n, jnp.int32(0), jnp.int32(0)
    kw = dict(lower=cfg.grid_lower, cell_size=cfg.cell_size, shape=cfg.grid_shape, max_per_cell=cfg.max_per_cell,
              skin=cfg.skin, capacity=cfg.pair_capacity)
    if cfg.broad_phase == "bodies":
        k = xs.shape[0] // state.pos.shape[0]
        rb = body_radii(bodies.sphere_offset, bodies.sphere_radius, k)
        return build_pairs_by_body(xs, bodies.sphere_radius, state.pos, rb, body_capacity=cfg.body_pair_capacity,
                                   **kw)
    i, j, n_pairs, max_cell = build_pairs(xs, bodies.sphere_radius, bodies.sphere_body, **kw)
    return i, j, n_pairs, max_cell, jnp.int32(0)


def verlet_history(state):
    """Near-ordered pair histories (entry k = near pair k) of one copy scattered back to the Verlet slots
    (P, 3) each; slots off the near list have no history (they do not touch)."""
    P = state.nbr.i.shape[0]
    z = jnp.zeros((P, 3), state.hist_t.dtype)
    c = state.nbr.c
    return z.at[c].set(state.hist_t, mode="drop"), z.at[c].set(state.hist_r, mode="drop")


def _select_near(cfg, state, xs, bodies, params, ht_verlet, hr_verlet):
    """The near-contact list from the Verlet list (pairs within contact_skin, compacted: their Verlet
    slot ``c`` and spheres ``ci``, ``cj``), the Verlet-ordered histories ``ht_verlet``, ``hr_verlet``
    (P, 3) gathered into near order, and the wall lists rebuilt with contact_skin."""
    nbr = state.nbr
    P, Pn = nbr.i.shape[0], state.hist_t.shape[0]
    if _native_lists(cfg):
        c, ci, cj, n_c, ht, hr = native.near_list(xs, bodies.sphere_radius, nbr.i, nbr.j, nbr.n_pairs, ht_verlet,
                                                  hr_verlet, cfg.contact_skin, Pn)
        state = state.replace(nbr=nbr.replace(c=c, ci=ci, cj=cj, n_c=n_c, xc_ref=xs), hist_t=ht, hist_r=hr)
        return _wall_lists(cfg, state, xs, bodies, params, cfg.contact_skin)
    c, n_c = contact_list(xs, bodies.sphere_radius, nbr.i, nbr.j, nbr.n_pairs, cfg.contact_skin)
    c = jnp.pad(c, (0, Pn - P), constant_values=P)  # near arrays: a whole number of kernel blocks
    valid = jnp.arange(Pn) < n_c
    s = jnp.minimum(c, P - 1)
    m = valid[:, None]
    state = state.replace(
        nbr=nbr.replace(c=jnp.where(valid, c, P), ci=jnp.where(valid, nbr.i[s], 0), cj=jnp.where(valid, nbr.j[s], 0),
                        n_c=n_c, xc_ref=xs),
        hist_t=jnp.where(m, ht_verlet[s], 0.0), hist_r=jnp.where(m, hr_verlet[s], 0.0))
    return _wall_lists(cfg, state, xs, bodies, params, cfg.contact_skin)


def _wall_lists(cfg, state, xs, bodies, params, skin):
    """Each wall's list of the spheres within r + ``skin`` (m) of it (history of the others cleared)."""
    if not state.wall_hist_t.shape[0]:
        return state
    nbr = state.nbr
    compact = native.wall_lists if _native_lists(cfg) else None
    wall_idx, wall_n, in_list = build_wall_lists(params.walls, state.wall_offset, xs, bodies.sphere_radius, skin,
                                                 nbr.wall_idx.shape[1], compact)
    overflow = nbr.overflow | jnp.any(wall_n > wall_idx.shape[1])
    # spheres off a wall's list cannot touch it before the next build: clear their history
    wall_hist_t = jnp.where(in_list[..., None], state.wall_hist_t, 0.0)
    wall_hist_r = jnp.where(in_list[..., None], state.wall_hist_r, 0.0)
    wall_ref = state.wall_offset
    nbr = nbr.replace(wall_idx=wall_idx, wall_n=wall_n, overflow=overflow, wall_ref=wall_ref, wall_cref=wall_ref)
    return state.replace(nbr=nbr, wall_hist_t=wall_hist_t, wall_hist_r=wall_hist_r)


def refresh_contacts(cfg, state, xs, bodies, params):
    """Near-contact refresh of one copy: the listed pairs and wall entries within contact_skin, compacted;
    the history of the pairs that drop out is cleared (they cannot touch before the next refresh)."""
    ht, hr = verlet_history(state)
    return _select_near(cfg, state, xs, bodies, params, ht, hr)


def kick_drift(cfg, state, bodies, params, h):
    """First half kick with the stored forces and the drift by ``h`` (s) of one copy; the walls move by
    their velocity x h, time and step advance (step only for h > 0)."""
    mass = params.particle.density * bodies.volume
    inertia = params.particle.density * bodies.inertia
    vel, L = kick(state.vel, state.angmom, state.force, state.torque, mass, 0.5 * h)
    pos, quat = drift(state.pos, vel, state.quat, L, inertia, h)
    return state.replace(pos=pos, vel=vel, quat=quat, angmom=L,
                         wall_offset=state.wall_offset + params.walls.velocity() * h,
                         time=state.time + h, step=state.step + jnp.asarray(h > 0, state.step.dtype))


def force_kick(cfg, state, xs, bodies, params, h, blocks=None):
    """Forces at sphere centres xs (S, 3) m and the second half kick by ``h`` (s) of one copy (the new
    forces and histories are stored for the next step)."""
    f, t, ht, hr, wht, whr = compute_forces(cfg, state, xs, bodies, params, h, blocks)
    mass = params.particle.density * bodies.volume
    vel, L = kick(state.vel, state.angmom, f, t, mass, 0.5 * h)
    return state.replace(vel=vel, angmom=L, force=f, torque=t, hist_t=ht, hist_r=hr,
                         wall_hist_t=wht, wall_hist_r=whr)


def _vmapped(fn, cfg, xs, bodies, params):
    """``state -> vmap(fn)(cfg, state, xs, bodies, params)`` over the batch."""
    return lambda s: jax.vmap(lambda s1, x1, b1, p1: fn(cfg, s1, x1, b1, p1))(s, xs, bodies, params)


def _lists_due(cfg, state, xs):
    """(Verlet rebuild due, near refresh due) of the batch at sphere centres xs (B, S, 3): ONE decision each
    for the whole batch (the refresh flag is False without the near-contact list)."""
    near = cfg.contact_skin > 0  # wall lists follow the near-contact refresh, not the Verlet build
    if cfg.rebuild_every > 0:
        need = (state.step[0] % cfg.rebuild_every) == 0
    else:
        need = _largest_displacement(state, xs, state.nbr.x_ref, state.nbr.wall_ref, walls=not near) > 0.5 * cfg.skin
    if not near:
        return need, jnp.asarray(False)
    moved = _largest_displacement(state, xs, state.nbr.xc_ref, state.nbr.wall_cref, walls=True)
    return need, moved > 0.5 * cfg.contact_skin


def _update_lists(cfg, state, xs, bodies, params, force_rebuild):
    """The batch's list maintenance at sphere centres xs (B, S, 3): a Verlet rebuild of every copy when
    due (ONE decision for the batch), else (near-contact list) a refresh when due.

    The update runs in a ``while_loop`` of 0 or 1 trips, not a ``lax.cond``: a loop's carry stays in place,
    while a ``cond`` over the whole state cost ~0.5 ms per step at 18,000 spheres on XLA's CPU backend even
    when nothing was due (four steps in five); the ``cond`` between rebuild and refresh runs only inside it."""
    need, need_c = _lists_due(cfg, state, xs)
    need = need | force_rebuild
    rebuild_all = _vmapped(rebuild, cfg, xs, bodies, params)
    if cfg.contact_skin > 0:
        refresh = _vmapped(refresh_contacts, cfg, xs, bodies, params)
        update, due = (lambda s: jax.lax.cond(need, rebuild_all, refresh, s)), need | need_c
    else:
        update, due = rebuild_all, need
    _, state = jax.lax.while_loop(lambda c: c[0], lambda c: (jnp.asarray(False), update(c[1])), (due, state))
    return state


def _first_half(cfg, state, bodies, params, h):
    """kick_drift of every copy and the sphere centres (B, S, 3) it gives."""
    state = jax.vmap(lambda s, b, p: kick_drift(cfg, s, b, p, h))(state, bodies, params)
    return state, jax.vmap(sphere_positions)(state.pos, state.quat, bodies)


def _second_half(cfg, state, xs, bodies, params, h):
    """Forces at xs over the lists as they are and the second half kick of every copy."""
    blocks = contact_blocks(cfg, state.nbr) if cfg.contact_skin > 0 else None  # one trip count for the batch
    return jax.vmap(lambda s, x, b, p: force_kick(cfg, s, x, b, p, h, blocks))(state, xs, bodies, params)


def batched_step(cfg, state, bodies, params, dt=None, force_rebuild=False):
    """One velocity-Verlet step of the whole batch (all arrays with a leading batch axis B).

    ``dt`` (s) defaults to ``cfg.dt``; a step with dt = 0 changes nothing but recomputes the
    forces (and, with ``force_rebuild``, the neighbour list): that is how states are refreshed.
    Returns the new state.
    """
    h = jnp.asarray(cfg.dt if dt is None else dt, state.pos.dtype)
    state, xs = _first_half(cfg, state, bodies, params, h)
    state = _update_lists(cfg, state, xs, bodies, params, force_rebuild)
    return _second_half(cfg, state, xs, bodies, params, h)


def _largest_displacement(state, xs, x_ref, wall_ref, walls: bool):
    """Largest sphere displacement (m) since ``x_ref`` (B, S, 3) over the whole batch, plus (``walls``) the
    largest wall displacement since ``wall_ref`` (B, W, 3) (a moving wall closes the gap to the spheres)."""
    disp = _largest_norm(xs - x_ref)
    if walls and state.wall_hist_t.shape[1]:
        disp = disp + _largest_norm(state.wall_offset - wall_ref)
    return disp


def _largest_norm(d):
    """max |d| (m) over the vectors d (..., 3), with the components moved to the leading axis first: XLA's CPU
    backend reduces the strided (..., 3) layout ~15x slower (benchmarks/README.md, "displacement check"); the
    same arithmetic per vector, so the same value bit for bit."""
    t = jnp.moveaxis(d, -1, 0).reshape(3, -1)
    return jnp.sqrt(jnp.max(t[0] ** 2 + t[1] ** 2 + t[2] ** 2))


def near_length(cfg, pair_capacity: int | None = None) -> int:
    """Length of the near-contact arrays and their histories: the pair capacity (default
    ``cfg.pair_capacity``) rounded up to a whole number of kernel blocks (the pair capacity itself
    without the near list)."""
    P = cfg.pair_capacity if pair_capacity is None else int(pair_capacity)
    if cfg.contact_skin <= 0:
        return P
    blk = contact_block_size(cfg, P)
    return -(-P // blk) * blk


def _fit(x, n):
    """x (B, P, ...) padded with zeros or truncated to n slots along axis 1."""
    if n >= x.shape[1]:
        return jnp.pad(x, [(0, 0), (0, n - x.shape[1])] + [(0, 0)] * (x.ndim - 2))
    return x[:, :n]


def resize_pairs(state, capacity: int, wall_capacity: int | None = None, config=None):
    """The batched state with its pair arrays padded (or truncated) to ``capacity`` slots and its wall
    lists to ``wall_capacity`` entries (at most S); the next build refills them (a forced rebuild
    must follow). With the near-contact list (``config.contact_skin > 0``) the near-ordered
    histories are laid out in Verlet order first, so the rebuild carries them by pair identity."""
    B = state.nbr.i.shape[0]
    nbr = state.nbr.replace(i=_fit(state.nbr.i, capacity), j=_fit(state.nbr.j, capacity))
    if config is not None and config.contact_skin > 0:
        ht, hr = jax.vmap(verlet_history)(state)
        Pn = near_length(config, capacity)
        ht, hr = _fit(_fit(ht, capacity), Pn), _fit(_fit(hr, capacity), Pn)
        # near entry k = Verlet slot k (slots >= capacity: none), until the rebuild selects the near pairs
        c = jnp.broadcast_to(jnp.where(jnp.arange(Pn) < capacity, jnp.arange(Pn), capacity).astype(jnp.int32), (B, Pn))
        z = jnp.zeros((B, Pn), jnp.int32)
        nbr = nbr.replace(c=c, ci=z, cj=z, n_c=jnp.zeros_like(state.nbr.n_c))
    else:
        ht, hr = _fit(state.hist_t, capacity), _fit(state.hist_r, capacity)
        nbr = nbr.replace(c=_fit(state.nbr.c, capacity), ci=_fit(state.nbr.ci, capacity),
                          cj=_fit(state.nbr.cj, capacity))
    if wall_capacity is not None:
        S = state.nbr.x_ref.shape[1]
        K = min(int(wall_capacity), S)
        W = state.nbr.wall_idx.shape[1]
        nbr = nbr.replace(wall_idx=jnp.full((B, W, K), S, jnp.int32))
    return state.replace(nbr=nbr, hist_t=ht, hist_r=hr)
