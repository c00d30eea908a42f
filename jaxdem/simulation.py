"""Batched simulation: static configuration, traced parameters, the pure step, ``lax.scan``
chunks and the driver with overflow regrowth and the Rayleigh check.

- ``Config`` (frozen, hashable): sizes, time step, skin, grid, model choices, dtype. Changing it
  recompiles. ``Params`` (pytree): materials, contact pairs, gravity, wall geometry and velocities;
  every leaf may carry a leading batch axis of length B; changing values never recompiles.
- The step is written for one copy and ``vmap``-ed over the batch, EXCEPT the neighbour-list
  rebuild decision: one ``lax.cond`` for the whole batch, taken when the largest sphere
  displacement over all copies exceeds skin / 2 (so a batch does not rebuild every copy every
  step, which a per-copy ``cond`` under ``vmap`` would do).
- float32 by default; ``Config(dtype="float64")`` needs JAX's x64 mode
  (``jax.config.update("jax_enable_x64", True)`` or ``with jax.enable_x64(True):``).
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .physics._pytree import pytree_dataclass
from .physics.forces import compute_forces, contact_block_size, contact_blocks, energies, sphere_positions
from .physics.integrate import angular_velocity, drift, kick
from .physics.materials import ContactPair, Material, rayleigh_time_step
from .physics.neighbors import build_pairs, build_wall_lists, contact_list, grid_for_box, pair_keys, remap_history
from .physics.state import Bodies, NeighborList, State
from .physics.walls import Walls, make_walls

from .physics.contact import ROLLING_REGISTRY as _ROLLING_REGISTRY  # noqa: E402

ROLLING_MODELS = tuple(_ROLLING_REGISTRY)  # names of the rolling-resistance models

#: default near-contact skin (x the largest sphere radius) of :meth:`Simulation.create`
CONTACT_SKIN_FRACTION = 0.1
#: with the near-contact list, 'auto' pair capacities hold at least this many Verlet pairs per sphere
NEAR_PAIR_SLOTS_PER_SPHERE = 2.0


@dataclasses.dataclass(frozen=True)
class Config:
    """Static configuration (hashable). Lengths m, times s.

    dt: time step; skin: Verlet skin; grid_lower, grid_shape, cell_size: the static cell grid
    (cell_size >= 2 r_max + skin); max_per_cell, pair_capacity: fixed capacities (overflow is
    detected; ``Simulation.run`` regrows them); rolling_model: 'edem' (constant directional torque
    with the body's own w and R_i = contact point to COM), 'cdt' (LIGGGHTS), 'epsd' (LIGGGHTS
    epsd2) or 'none'; rolling_omega_reg (rad/s): regularisation of w/|w| below this speed;
    limit_normal_force: clip the total normal force at 0 (default False: restitution = e); rebuild_every: 0 = skin criterion,
    k > 0 = rebuild every k steps (for tests); dtype: 'float32' or 'float64'; wall_capacity:
    length of each wall's candidate list (spheres within r + skin of the wall at the last build;
    0 = size at init_state, >= S = every sphere, i.e. no list); contact_skin (m): near-contact
    list (0 = off: the contact kernel runs over every Verlet slot): the pairs and wall entries
    closer than r_i + r_j + contact_skin (r + contact_skin for walls) are compacted at a cheap
    refresh whenever a sphere (plus a wall) has moved contact_skin / 2, and the kernel runs over
    them only, in blocks of contact_block entries (a dynamic trip count). The Verlet list (skin)
    is then only the candidate set of the refresh, so it may be generous.
    """

    dt: float
    skin: float
    cell_size: float
    grid_lower: tuple
    grid_shape: tuple
    max_per_cell: int
    pair_capacity: int
    rolling_model: str = "edem"
    rolling_omega_reg: float = 0.1
    limit_normal_force: bool = False
    rebuild_every: int = 0
    dtype: str = "float32"
    wall_capacity: int = 0
    contact_skin: float = 0.0
    contact_block: int = 256

    def __post_init__(self):
        if self.rolling_model not in ROLLING_MODELS:
            raise ValueError(f"rolling_model={self.rolling_model!r} is not one of {ROLLING_MODELS}")
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"dtype={self.dtype!r} is not one of 'float32', 'float64'")
        if not self.dt > 0:
            raise ValueError(f"dt={self.dt!r} is out of range: allowed > 0 s")
        if not self.skin > 0:
            raise ValueError(f"skin={self.skin!r} is out of range: allowed > 0 m")
        if not 0 <= self.contact_skin <= self.skin:
            raise ValueError(f"contact_skin={self.contact_skin!r} is out of range: allowed [0, skin={self.skin!r}] m")
        if self.contact_block < 1:
            raise ValueError(f"contact_block={self.contact_block!r} is out of range: allowed >= 1")
        if self.max_per_cell < 0 or self.pair_capacity < 0 or self.wall_capacity < 0:
            raise ValueError("max_per_cell and pair_capacity must be >= 1 (or 0: size at init_state)")


@pytree_dataclass
class Params:
    """Traced parameters (each leaf scalar-shaped per copy, optionally with a leading batch axis).

    particle: the seed ``Material``; wall: the wall ``Material`` (steel); pp: seed-seed
    ``ContactPair``; pw: seed-wall ``ContactPair``; gravity (3,) m/s^2; walls: ``Walls``.
    """

    particle: Material
    wall: Material
    pp: ContactPair
    pw: ContactPair
    gravity: object
    walls: Walls

    @classmethod
    def create(cls, *, density, youngs_modulus, poisson_ratio, restitution_pp, friction_pp,
               rolling_friction_pp, restitution_pw, friction_pw, rolling_friction_pw,
               walls: Walls | None = None, wall_material: Material | None = None,
               gravity=(0.0, 0.0, -9.81)) -> "Params":
        """Params from the flat parameter names of the calibration (scalars or (B,) arrays)."""
        return cls(
            particle=Material(density, youngs_modulus, poisson_ratio),
            wall=wall_material if wall_material is not None else Material.steel(),
            pp=ContactPair(restitution_pp, friction_pp, rolling_friction_pp),
            pw=ContactPair(restitution_pw, friction_pw, rolling_friction_pw),
            gravity=np.asarray(gravity, float),
            walls=walls if walls is not None else make_walls(),
        )

    def with_wall_velocity(self, *, plane=None, cylinder=None, velocity=(0.0, 0.0, 0.0)) -> "Params":
        """A copy with plane number ``plane`` or cylinder number ``cylinder`` moving at ``velocity``
        (m/s); the batch axis, if any, is kept."""
        w = self.walls
        if cylinder is not None:
            v = np.array(w.cylinder_velocity, dtype=float)
            v[..., cylinder, :] = velocity
            w = w.replace(cylinder_velocity=v)
        if plane is not None:
            v = np.array(w.plane_velocity, dtype=float)
            v[..., plane, :] = velocity
            w = w.replace(plane_velocity=v)
        return self.replace(walls=w)


# base (per-copy) number of dimensions of every Params leaf, used to add / check the batch axis
class _Nd:
    """Placeholder leaf holding a base number of dimensions (skips value validation)."""

    def __init__(self, nd):
        self.nd = nd


def _params_base_ndims(p: Params) -> Params:
    m = Material(_Nd(0), _Nd(0), _Nd(0))
    cp = ContactPair(_Nd(0), _Nd(0), _Nd(0))
    w = Walls(_Nd(2), _Nd(2), _Nd(2), _Nd(2), _Nd(1), _Nd(1), _Nd(2))
    return Params(particle=m, wall=m, pp=cp, pw=cp, gravity=_Nd(1), walls=w)


def _leaves_with_base(p: Params):
    return zip(jax.tree.leaves(p), [b.nd for b in jax.tree.leaves(_params_base_ndims(p))])


def batch_size_of(p: Params) -> int:
    """Batch size implied by the leaves of ``p`` (1 when nothing is batched)."""
    sizes = {np.shape(x)[0] for x, nd in _leaves_with_base(p) if np.ndim(x) == nd + 1}
    if len(sizes) > 1:
        raise ValueError(f"parameters have inconsistent batch sizes {sorted(sizes)}")
    return sizes.pop() if sizes else 1


def broadcast_params(p: Params, batch: int, dtype) -> Params:
    """Give every leaf of ``p`` the leading batch axis ``batch`` (scalars are repeated)."""
    leaves, treedef = jax.tree.flatten(p)
    bases = [b.nd for b in jax.tree.leaves(_params_base_ndims(p))]
    out = []
    for x, nd in zip(leaves, bases):
        x = jnp.asarray(x, dtype)
        if x.ndim == nd:
            x = jnp.broadcast_to(x, (batch,) + x.shape)
        elif x.ndim != nd + 1 or x.shape[0] != batch:
            raise ValueError(f"parameter leaf of shape {x.shape} does not fit batch size {batch}")
        out.append(x)
    return jax.tree.unflatten(treedef, out)


def _broadcast_bodies(b: Bodies, batch: int, dtype) -> Bodies:
    def f(x, nd, dt):
        x = jnp.asarray(x, dt)
        return jnp.broadcast_to(x, (batch,) + x.shape) if x.ndim == nd else x
    return Bodies(f(b.sphere_body, 1, jnp.int32), f(b.sphere_offset, 2, dtype), f(b.sphere_radius, 1, dtype),
                  f(b.volume, 1, dtype), f(b.inertia, 2, dtype))


# ---- the step ---------------------------------------------------------------------------------

def _rebuild_one(cfg: Config, state: State, xs, bodies: Bodies, params: Params) -> State:
    S = xs.shape[0]
    nbr = state.nbr
    i, j, n_pairs, max_cell = build_pairs(
        xs, bodies.sphere_radius, bodies.sphere_body, lower=cfg.grid_lower, cell_size=cfg.cell_size,
        shape=cfg.grid_shape, max_per_cell=cfg.max_per_cell, skin=cfg.skin, capacity=cfg.pair_capacity)
    sentinel = S * S
    old = pair_keys(nbr.i, nbr.j, nbr.n_pairs, S)
    new = pair_keys(i, j, n_pairs, S)
    near = cfg.contact_skin > 0
    ht, hr = _verlet_history(state) if near else (state.hist_t, state.hist_r)
    hist_t, hist_r = remap_history(old, new, sentinel, ht, hr)
    overflow = nbr.overflow | (n_pairs > cfg.pair_capacity) | (max_cell > cfg.max_per_cell)
    nbr = nbr.replace(i=i, j=j, n_pairs=n_pairs, max_cell=max_cell, overflow=overflow, x_ref=xs,
                      n_builds=nbr.n_builds + 1)
    if near:
        return _select_near_one(cfg, state.replace(nbr=nbr), xs, bodies, params, hist_t, hist_r)
    state = state.replace(nbr=nbr, hist_t=hist_t, hist_r=hist_r)
    return _build_wall_lists_one(cfg, state, xs, bodies, params, cfg.skin)


def _verlet_history(state: State):
    """Near-ordered pair histories (entry k = near pair k) scattered back to the Verlet slots (P, 3);
    slots off the near list have no history (they do not touch)."""
    P = state.nbr.i.shape[0]
    z = jnp.zeros((P, 3), state.hist_t.dtype)
    c = state.nbr.c
    return z.at[c].set(state.hist_t, mode="drop"), z.at[c].set(state.hist_r, mode="drop")


def _select_near_one(cfg: Config, state: State, xs, bodies: Bodies, params: Params, ht_verlet, hr_verlet) -> State:
    """The near-contact list from the Verlet list (pairs within contact_skin, compacted: their Verlet
    slot ``c`` and spheres ``ci``, ``cj``), the Verlet-ordered histories ``ht_verlet``, ``hr_verlet``
    gathered into near order, and the wall lists rebuilt with contact_skin."""
    nbr = state.nbr
    P, Pn = nbr.i.shape[0], state.hist_t.shape[0]
    c, n_c = contact_list(xs, bodies.sphere_radius, nbr.i, nbr.j, nbr.n_pairs, cfg.contact_skin)
    c = jnp.pad(c, (0, Pn - P), constant_values=P)  # near arrays: a whole number of kernel blocks
    valid = jnp.arange(Pn) < n_c
    s = jnp.minimum(c, P - 1)
    m = valid[:, None]
    state = state.replace(
        nbr=nbr.replace(c=jnp.where(valid, c, P), ci=jnp.where(valid, nbr.i[s], 0), cj=jnp.where(valid, nbr.j[s], 0),
                        n_c=n_c, xc_ref=xs),
        hist_t=jnp.where(m, ht_verlet[s], 0.0), hist_r=jnp.where(m, hr_verlet[s], 0.0))
    return _build_wall_lists_one(cfg, state, xs, bodies, params, cfg.contact_skin)


def _build_wall_lists_one(cfg: Config, state: State, xs, bodies: Bodies, params: Params, skin) -> State:
    """Each wall's list of the spheres within r + ``skin`` of it (history of the others cleared)."""
    if not state.wall_hist_t.shape[0]:
        return state
    nbr = state.nbr
    wall_idx, wall_n, in_list = build_wall_lists(
        params.walls, state.plane_offset, state.cylinder_offset, xs, bodies.sphere_radius, skin,
        nbr.wall_idx.shape[1])
    overflow = nbr.overflow | jnp.any(wall_n > wall_idx.shape[1])
    # spheres off a wall's list cannot touch it before the next build: clear their history
    wall_hist_t = jnp.where(in_list[..., None], state.wall_hist_t, 0.0)
    wall_hist_r = jnp.where(in_list[..., None], state.wall_hist_r, 0.0)
    wall_ref = jnp.concatenate([state.plane_offset, state.cylinder_offset], 0)
    nbr = nbr.replace(wall_idx=wall_idx, wall_n=wall_n, overflow=overflow, wall_ref=wall_ref, wall_cref=wall_ref)
    return state.replace(nbr=nbr, wall_hist_t=wall_hist_t, wall_hist_r=wall_hist_r)


def _refresh_contacts_one(cfg: Config, state: State, xs, bodies: Bodies, params: Params) -> State:
    """Near-contact refresh: the listed pairs and wall entries within contact_skin, compacted; the
    history of the pairs that drop out is cleared (they cannot touch before the next refresh)."""
    ht, hr = _verlet_history(state)
    return _select_near_one(cfg, state, xs, bodies, params, ht, hr)


def _kick_drift_one(cfg: Config, state: State, bodies: Bodies, params: Params, h) -> State:
    mass = params.particle.density * bodies.volume
    inertia = params.particle.density * bodies.inertia
    vel, L = kick(state.vel, state.angmom, state.force, state.torque, mass, 0.5 * h)
    pos, quat = drift(state.pos, vel, state.quat, L, inertia, h)
    return state.replace(pos=pos, vel=vel, quat=quat, angmom=L,
                         plane_offset=state.plane_offset + params.walls.plane_velocity * h,
                         cylinder_offset=state.cylinder_offset + params.walls.cylinder_velocity * h,
                         time=state.time + h, step=state.step + jnp.asarray(h > 0, state.step.dtype))


def _force_kick_one(cfg: Config, state: State, xs, bodies: Bodies, params: Params, h, blocks=None) -> State:
    f, t, ht, hr, wht, whr = compute_forces(cfg, state, xs, bodies, params, h, blocks)
    mass = params.particle.density * bodies.volume
    vel, L = kick(state.vel, state.angmom, f, t, mass, 0.5 * h)
    return state.replace(vel=vel, angmom=L, force=f, torque=t, hist_t=ht, hist_r=hr,
                         wall_hist_t=wht, wall_hist_r=whr)


def batched_step(cfg: Config, state: State, bodies: Bodies, params: Params, dt=None,
                 force_rebuild=False) -> State:
    """One velocity-Verlet step of the whole batch (all arrays with a leading batch axis).

    ``dt`` (s) defaults to ``cfg.dt``; a step with dt = 0 changes nothing but recomputes the
    forces (and, with ``force_rebuild``, the neighbour list): that is how states are refreshed.
    """
    h = jnp.asarray(cfg.dt if dt is None else dt, state.pos.dtype)
    state = jax.vmap(lambda s, b, p: _kick_drift_one(cfg, s, b, p, h))(state, bodies, params)
    xs = jax.vmap(sphere_positions)(state.pos, state.quat, bodies)
    near = cfg.contact_skin > 0  # wall lists follow the near-contact refresh, not the Verlet build
    if cfg.rebuild_every > 0:
        need = (state.step[0] % cfg.rebuild_every) == 0
    else:
        need = _largest_displacement(state, xs, state.nbr.x_ref, state.nbr.wall_ref, walls=not near) > 0.5 * cfg.skin
    need = need | force_rebuild
    rebuild = lambda s: jax.vmap(lambda s1, x1, b1, p1: _rebuild_one(cfg, s1, x1, b1, p1))(s, xs, bodies, params)
    if near:
        refresh = lambda s: jax.vmap(lambda s1, x1, b1, p1: _refresh_contacts_one(cfg, s1, x1, b1, p1))(
            s, xs, bodies, params)
        need_c = _largest_displacement(state, xs, state.nbr.xc_ref, state.nbr.wall_cref, walls=True) > 0.5 * cfg.contact_skin
        state = jax.lax.cond(need, rebuild, lambda s: jax.lax.cond(need_c, refresh, lambda s1: s1, s), state)
    else:
        state = jax.lax.cond(need, rebuild, lambda s: s, state)
    blocks = contact_blocks(cfg, state.nbr) if near else None  # one trip count for the batch
    return jax.vmap(lambda s, x, b, p: _force_kick_one(cfg, s, x, b, p, h, blocks))(state, xs, bodies, params)


def _largest_displacement(state: State, xs, x_ref, wall_ref, walls: bool):
    """Largest sphere displacement since ``x_ref`` over the whole batch, plus (``walls``) the largest
    wall displacement since ``wall_ref`` (a moving wall closes the gap to the spheres too)."""
    dx = xs - x_ref
    disp = jnp.sqrt(jnp.max(dx[..., 0] ** 2 + dx[..., 1] ** 2 + dx[..., 2] ** 2))
    if walls and state.wall_hist_t.shape[1]:
        dw = jnp.concatenate([state.plane_offset, state.cylinder_offset], 1) - wall_ref
        disp = disp + jnp.sqrt(jnp.max(dw[..., 0] ** 2 + dw[..., 1] ** 2 + dw[..., 2] ** 2))
    return disp


# compiled functions keyed by (kind, Config): a Config fully determines the traced program
# (shapes and dtypes of the arguments are handled by jax.jit's own cache)
_COMPILED: dict = {}


class Simulation:
    """A batch of B independent copies of one particle system with walls.

    Build with :meth:`create`; make a state with :meth:`init_state`; advance with :meth:`run`.
    The object caches compiled chunk functions; :meth:`run` may regrow ``config`` (pair and cell
    capacities) when an overflow is detected, returning a state with the new capacity.
    """

    def __init__(self, config: Config, bodies: Bodies):
        self.config = config
        self.bodies_np = bodies
        self._cache = _COMPILED  # shared by all simulations: equal Configs share compiled code

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def create(cls, bodies: Bodies, *, dt: float, domain, skin: float | None = None,
               rolling_model: str = "edem", dtype: str = "float32", pair_capacity: int | None = None,
               max_per_cell: int | None = None, contact_skin: float | None = None, **kw) -> "Simulation":
        """Simulation for ``bodies`` in the box ``domain = (lower (3,), upper (3,))`` (m; the cell grid
        covers it; spheres outside still interact, at higher cell occupancy).

        skin defaults to 0.4 x the largest sphere radius; contact_skin (the near-contact list, see
        :class:`Config`) to :data:`CONTACT_SKIN_FRACTION` x the largest sphere radius (0 turns it
        off; at most ``skin``). The capacities default to 'auto': sized
        by ``init_state`` from the initial positions (1.5 x the pairs found + 16, the fullest cell
        x 1.5 + 4) and regrown by ``run`` when exceeded. Other keywords go to :class:`Config`.
        """
        r = np.asarray(bodies.sphere_radius, float)
        rmax = float(r.max())
        skin = 0.4 * rmax if skin is None else float(skin)
        contact_skin = min(CONTACT_SKIN_FRACTION * rmax, skin) if contact_skin is None else float(contact_skin)
        cell = 2 * rmax + skin
        lower, shape = grid_for_box(domain[0], domain[1], cell)
        # capacities None: sized at init_state from the initial positions (0 = auto)
        max_per_cell = 0 if max_per_cell is None else int(max_per_cell)
        pair_capacity = 0 if pair_capacity is None else int(pair_capacity)
        cfg = Config(dt=float(dt), skin=skin, cell_size=cell, grid_lower=lower, grid_shape=shape,
                     max_per_cell=int(max_per_cell), pair_capacity=int(pair_capacity),
                     rolling_model=rolling_model, dtype=dtype, contact_skin=contact_skin, **kw)
        return cls(cfg, bodies)

    @property
    def dtype(self):
        if self.config.dtype == "float64" and not jax.config.jax_enable_x64:
            raise RuntimeError('Config(dtype="float64") needs JAX x64 mode: call '
                               'jax.config.update("jax_enable_x64", True) first (or use `with jax.enable_x64(True):`)')
        return jnp.float64 if self.config.dtype == "float64" else jnp.float32

    def bodies(self, batch: int) -> Bodies:
        return _broadcast_bodies(self.bodies_np, batch, self.dtype)

    def check_time_step(self, params: Params):
        """Raise ValueError if dt exceeds the Rayleigh time step of any copy (smallest sphere)."""
        rmin = float(np.min(np.asarray(self.bodies_np.sphere_radius)))
        tr = float(np.min(rayleigh_time_step(params.particle, rmin)))
        if self.config.dt > tr:
            raise ValueError(f"dt={self.config.dt!r} s is above the Rayleigh time step {tr:.4g} s "
                             f"(smallest sphere radius {rmin:.4g} m, most critical parameter set); "
                             f"choose dt <= fraction x {tr:.4g} s, e.g. with materials.rayleigh_time_step")

    def init_state(self, params: Params, positions, quaternions=None, velocities=None,
                   angular_velocities=None, batch: int | None = None) -> State:
        """Initial state: positions (N, 3) or (B, N, 3) m; quaternions (w, x, y, z) default identity;
        velocities m/s and angular_velocities rad/s (world) default zero. Builds the neighbour
        list and the initial forces (so the first half kick is consistent)."""
        dt_ = self.dtype
        B = batch or max(batch_size_of(params), np.shape(positions)[0] if np.ndim(positions) == 3 else 1)
        pb = broadcast_params(params, B, dt_)
        bodies = self.bodies(B)
        N, S = self.bodies_np.n_bodies, self.bodies_np.n_spheres

        def bc(x, shape):
            x = jnp.asarray(x, dt_)
            return jnp.broadcast_to(x, (B,) + shape) if x.ndim == len(shape) else x

        pos = bc(positions, (N, 3))
        quat = bc(jnp.array([1.0, 0, 0, 0]) if quaternions is None else quaternions, (4,) if quaternions is None else (N, 4))
        if quat.ndim == 2:
            quat = jnp.broadcast_to(quat[:, None, :], (B, N, 4))
        quat = quat / jnp.linalg.norm(quat, axis=-1, keepdims=True)
        vel = bc(jnp.zeros(3) if velocities is None else velocities, (3,) if velocities is None else (N, 3))
        vel = jnp.broadcast_to(vel if vel.ndim == 3 else vel[:, None, :], (B, N, 3))
        inertia = pb.particle.density[:, None, None] * bodies.inertia
        if angular_velocities is None:
            L = jnp.zeros((B, N, 3), dt_)
        else:
            w = bc(angular_velocities, (N, 3))
            from .physics.integrate import quat_to_matrix
            R = quat_to_matrix(quat)
            wb = jnp.einsum("bnji,bnj->bni", R, w)
            L = jnp.einsum("bnij,bnj->bni", R, wb * inertia)
        Wp, Wc = params.walls.n_planes, params.walls.n_cylinders
        W = Wp + Wc
        if self.config.pair_capacity == 0 or self.config.max_per_cell == 0 or self.config.wall_capacity == 0:
            self._size_capacities(np.asarray(jax.vmap(sphere_positions)(pos, quat, bodies)), pb)
        P = self.config.pair_capacity
        Pn = near_length(self.config)
        K = min(self.config.wall_capacity, S)
        nbr = NeighborList(i=jnp.zeros((B, P), jnp.int32), j=jnp.zeros((B, P), jnp.int32),
                           n_pairs=jnp.zeros(B, jnp.int32), max_cell=jnp.zeros(B, jnp.int32),
                           overflow=jnp.zeros(B, bool), x_ref=jnp.zeros((B, S, 3), dt_),
                           n_builds=jnp.zeros(B, jnp.int32), wall_idx=jnp.full((B, W, K), S, jnp.int32),
                           wall_n=jnp.zeros((B, W), jnp.int32), wall_ref=jnp.zeros((B, W, 3), dt_),
                           c=jnp.full((B, Pn), P, jnp.int32), ci=jnp.zeros((B, Pn), jnp.int32),
                           cj=jnp.zeros((B, Pn), jnp.int32), n_c=jnp.zeros(B, jnp.int32),
                           xc_ref=jnp.zeros((B, S, 3), dt_), wall_cref=jnp.zeros((B, W, 3), dt_))
        z = lambda *s: jnp.zeros((B,) + s, dt_)
        st = State(pos=pos, vel=vel, quat=quat, angmom=L, force=z(N, 3), torque=z(N, 3),
                   plane_offset=z(Wp, 3), cylinder_offset=z(Wc, 3), time=z(), step=jnp.zeros(B, jnp.int32),
                   nbr=nbr, hist_t=z(Pn, 3), hist_r=z(Pn, 3), wall_hist_t=z(W, S, 3), wall_hist_r=z(W, S, 3))
        return self._refresh(st, pb)

    def _size_capacities(self, xs: np.ndarray, pb: Params):
        """Resolve 'auto' capacities from sphere centres xs (B, S, 3) (numpy, before compiling)."""
        from .physics.neighbors import count_pairs_numpy, max_cell_numpy

        cfg, b = self.config, self.bodies_np
        r, body = np.asarray(b.sphere_radius), np.asarray(b.sphere_body)
        r = r if r.ndim == 1 else r[0]
        body = body if body.ndim == 1 else body[0]
        if cfg.pair_capacity == 0:
            need = max(count_pairs_numpy(x, r, body, cfg.skin) for x in xs)
            cap = int(1.5 * need) + 16
            if cfg.contact_skin > 0:
                # the kernel runs over the near contacts only, an unused Verlet slot costs a distance
                # at each refresh: room for a settled bed from the start (a regrowth recompiles)
                cap = max(cap, int(NEAR_PAIR_SLOTS_PER_SPHERE * xs.shape[1]))
            cfg = dataclasses.replace(cfg, pair_capacity=-(-cap // 256) * 256)  # rounded: fewer distinct programs
        if cfg.max_per_cell == 0:
            occ = max(max_cell_numpy(x, cfg.grid_lower, cfg.cell_size, cfg.grid_shape) for x in xs)
            cfg = dataclasses.replace(cfg, max_per_cell=-(-(int(1.5 * occ) + 4) // 4) * 4)
        if cfg.wall_capacity == 0:
            from .physics.walls import wall_geometry

            S = xs.shape[1]
            walls0 = jax.tree.map(lambda a: a[0], pb.walls)
            W = walls0.n_walls
            need = 0
            for x in xs:
                if W:
                    d, _, _ = wall_geometry(walls0, jnp.zeros((walls0.n_planes, 3)), jnp.zeros((walls0.n_cylinders, 3)),
                                            jnp.asarray(x), jnp.asarray(r))
                    need = max(need, int(np.max(np.sum(np.asarray(d) > -cfg.skin, axis=1))))
            cfg = dataclasses.replace(cfg, wall_capacity=min(S, int(1.5 * need) + 16))
        self.config = cfg

    def _refresh(self, state: State, pb: Params) -> State:
        """Rebuild the neighbour list (history kept) and recompute forces at the current state
        (a zero-length step through the same compiled function as ``run``)."""
        state = self._chunk_fn()(state, self.bodies(state.pos.shape[0]), pb, 1, 0.0, True)
        return self._grow_if_needed(state, pb)

    def _grow_if_needed(self, state: State, pb: Params) -> State:
        """After an overflow at init: regrow the capacities and refresh the state."""
        if not self._grow(state):
            return state
        state = resize_pairs(state, self.config.pair_capacity, self.config.wall_capacity, self.config)
        state = state.replace(nbr=state.nbr.replace(overflow=jnp.zeros_like(state.nbr.overflow)))
        return self._refresh(state, pb)

    def _grow(self, state: State) -> bool:
        """If ``state`` flags an overflow, enlarge ``self.config``'s capacities; return whether it did."""
        if not bool(np.any(np.asarray(state.nbr.overflow))):
            return False
        need_p = int(np.max(np.asarray(state.nbr.n_pairs)))
        need_c = int(np.max(np.asarray(state.nbr.max_cell)))
        cfg = self.config
        new_p = max(cfg.pair_capacity, int(1.5 * need_p) + 64)
        new_c = max(cfg.max_per_cell, int(1.25 * need_c) + 4)
        new_w = cfg.wall_capacity
        if state.nbr.wall_n.shape[-1]:
            need_w = int(np.max(np.asarray(state.nbr.wall_n)))
            if need_w > state.nbr.wall_idx.shape[-1]:
                new_w = max(cfg.wall_capacity, int(1.5 * need_w) + 16)
        if (new_p, new_c, new_w) == (cfg.pair_capacity, cfg.max_per_cell, cfg.wall_capacity):
            # The overflow flag is sticky over a chunk, but the counts above are those of the LAST
            # build in it: an overflow at an earlier build may no longer show. Without this branch the
            # chunk would be repeated with the same capacities forever; grow all of them instead.
            n_spheres = int(state.nbr.x_ref.shape[-2])
            new_p = int(1.5 * cfg.pair_capacity) + 64
            new_c = int(1.25 * cfg.max_per_cell) + 4
            if state.nbr.wall_n.shape[-1]:
                new_w = min(max(int(1.5 * cfg.wall_capacity), cfg.wall_capacity + 16), n_spheres)
        self.config = dataclasses.replace(cfg, pair_capacity=new_p, max_per_cell=new_c, wall_capacity=new_w)
        return True

    # -- running ------------------------------------------------------------------------------
    def _chunk_fn(self) -> Callable:
        """The compiled chunk (one per Config): (state, bodies, params, n_steps, dt, force_rebuild)."""
        key = ("chunk", self.config)
        if key not in self._cache:
            cfg = self.config

            def chunk(state, bodies, params, n_steps, dt, force_rebuild):
                def body(k, s):
                    return batched_step(cfg, s, bodies, params, dt, force_rebuild & (k == 0))
                return jax.lax.fori_loop(0, n_steps, body, state)
            if len(self._cache) >= 64:  # bounded: drop the oldest compiled program
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = jax.jit(chunk)
        return self._cache[key]

    def run(self, state: State, params: Params, n_steps: int, chunk: int = 1000,
            callback: Callable | None = None) -> State:
        """Advance every copy by ``n_steps`` steps, in ``lax.scan`` chunks of ``chunk`` steps.

        After each chunk the overflow flags are checked: on overflow the capacities are regrown
        (``self.config`` changes) and the chunk is repeated from its start, so no contact is lost.
        ``callback(state)`` is called after every chunk. Raises ValueError if dt exceeds the
        Rayleigh time step of any parameter set.
        """
        if n_steps < 0:
            raise ValueError(f"n_steps={n_steps!r} is out of range: allowed >= 0")
        self.check_time_step(params)
        B = state.pos.shape[0]
        pb = broadcast_params(params, B, self.dtype)
        done = 0
        rebuild_first = False
        while done < n_steps:
            k = min(chunk, n_steps - done)
            new = self._chunk_fn()(state, self.bodies(B), pb, k, self.config.dt, rebuild_first)
            if self._grow(new):
                # repeat the chunk from its start with the larger capacities; its first step
                # rebuilds the list (history carried by pair identity), so nothing is lost
                state = resize_pairs(state, self.config.pair_capacity, self.config.wall_capacity, self.config)
                rebuild_first = True
                continue
            state = new
            rebuild_first = False
            done += k
            if callback is not None:
                callback(state)
        return state

    # -- read-out -----------------------------------------------------------------------------
    def energies(self, state: State, params: Params) -> dict:
        """Per-copy energies (B,) (J): kinetic_translational, kinetic_rotational, gravitational,
        elastic_normal, and kinetic (the sum of the two kinetic parts)."""
        B = state.pos.shape[0]
        pb = broadcast_params(params, B, self.dtype)
        key = ("energies", self.config)
        if key not in self._cache:
            cfg = self.config
            self._cache[key] = jax.jit(jax.vmap(lambda s, b, p: energies(cfg, s, b, p)))
        e = self._cache[key](state, self.bodies(B), pb)
        e = {k: np.asarray(v) for k, v in e.items()}
        e["kinetic"] = e["kinetic_translational"] + e["kinetic_rotational"]
        return e

    def kinetic_energy(self, state: State, params: Params) -> np.ndarray:
        """Total kinetic energy (translational + rotational) of each copy, (B,) J."""
        return self.energies(state, params)["kinetic"]

    def angular_velocity(self, state: State, params: Params) -> np.ndarray:
        """World angular velocities (B, N, 3) rad/s."""
        B = state.pos.shape[0]
        pb = broadcast_params(params, B, self.dtype)
        inertia = pb.particle.density[:, None, None] * self.bodies(B).inertia
        return np.asarray(jax.vmap(angular_velocity)(state.quat, state.angmom, inertia))

    def sphere_positions(self, state: State) -> np.ndarray:
        """World centres of all spheres (B, S, 3) m."""
        B = state.pos.shape[0]
        return np.asarray(jax.vmap(sphere_positions)(state.pos, state.quat, self.bodies(B)))


def near_length(cfg: Config) -> int:
    """Length of the near-contact arrays and their histories: the pair capacity rounded up to a whole
    number of kernel blocks (the pair capacity itself without the near list)."""
    P = cfg.pair_capacity
    if cfg.contact_skin <= 0:
        return P
    blk = contact_block_size(cfg, P)
    return -(-P // blk) * blk


def resize_pairs(state: State, capacity: int, wall_capacity: int | None = None, config: Config | None = None) -> State:
    """The state with its pair arrays padded (or truncated) to ``capacity`` slots and its wall
    lists to ``wall_capacity`` entries (at most S); the next build refills them (a forced rebuild
    must follow). With the near-contact list (``config.contact_skin > 0``) the near-ordered
    histories are laid out in Verlet order first, so the rebuild carries them by pair identity."""
    P = state.nbr.i.shape[1]

    def fit(x, n=capacity):
        if n >= x.shape[1]:
            pad = [(0, 0), (0, n - x.shape[1])] + [(0, 0)] * (x.ndim - 2)
            return jnp.pad(x, pad)
        return x[:, :n]
    B = state.nbr.i.shape[0]
    nbr = state.nbr.replace(i=fit(state.nbr.i), j=fit(state.nbr.j))
    ht, hr = state.hist_t, state.hist_r
    if config is not None and config.contact_skin > 0:
        ht, hr = jax.vmap(_verlet_history)(state)
        Pn = near_length(dataclasses.replace(config, pair_capacity=int(capacity)))
        ht, hr = fit(fit(ht), Pn), fit(fit(hr), Pn)
        # near entry k = Verlet slot k (slots >= capacity: none), until the rebuild selects the near pairs
        c = jnp.broadcast_to(jnp.where(jnp.arange(Pn) < capacity, jnp.arange(Pn), capacity).astype(jnp.int32), (B, Pn))
        z = jnp.zeros((B, Pn), jnp.int32)
        nbr = nbr.replace(c=c, ci=z, cj=z, n_c=jnp.zeros_like(state.nbr.n_c))
    else:
        ht, hr = fit(ht), fit(hr)
        nbr = nbr.replace(c=fit(state.nbr.c), ci=fit(state.nbr.ci), cj=fit(state.nbr.cj))
    if wall_capacity is not None:
        S = state.nbr.x_ref.shape[1]
        K = min(int(wall_capacity), S)
        B, W = state.nbr.wall_idx.shape[:2]
        nbr = nbr.replace(wall_idx=jnp.full((B, W, K), S, jnp.int32))
    return state.replace(nbr=nbr, hist_t=ht, hist_r=hr)
