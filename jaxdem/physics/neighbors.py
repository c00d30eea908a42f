"""Neighbour search: cell binning and a Verlet half list with skin, fixed capacity, overflow flag,
and the history remap by pair identity.

Build (``build_pairs``): sphere centres are binned into a static grid of cubic cells of edge
``cell_size`` >= 2 r_max + skin (spheres outside the grid box are clamped into its border
cells, which keeps the search complete; only the occupancy grows). Spheres are sorted by cell
(one packed row per sphere, so each candidate costs one row gather);
for each sphere the own cell and 13 "forward" neighbour cells (a half stencil, so each pair is
visited once) are scanned, up to ``max_per_cell`` spheres per cell. Pairs of spheres of the SAME
body are excluded here, at build time. Kept: |x_i - x_j| < r_i + r_j + skin. The pairs are
compacted into ``capacity`` slots and sorted by the key i * S + j (i < j). The true number of
pairs and the largest cell occupancy are returned, so an overflow of either capacity is detected
(never silently dropped): ``Simulation.run`` regrows the capacities and repeats the chunk.

Remap (``remap_history``): per-pair history arrays follow their pair key into the new list
(binary search in the old sorted keys); new pairs start from zero.
Rebuild criterion: one decision for the whole batch (see ``simulate``): the largest sphere
displacement since the last build over ALL copies exceeds skin / 2.
"""
from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np

from ._pytree import pytree_dataclass
from ._vec import dot3

@pytree_dataclass
class NeighborList:
    """Half list of sphere pairs (i < j, different bodies) within r_i + r_j + skin at the last
    build, sorted by the pair key i * S + j; slots >= ``n_pairs`` are padding.

    n_pairs: pairs found at the last build (may EXCEED the capacity: then ``overflow`` is set);
    max_cell: largest cell occupancy seen at the last build; overflow: sticky flag (pair or cell
    capacity exceeded at some build since the flag was cleared); x_ref (S, 3): sphere centres at
    the last build; n_builds: builds so far. Walls: wall_idx (W, K) the spheres within r + skin of
    each wall at the last build (padding = S), wall_n (W,) their true numbers, wall_ref (W, 3) the
    wall displacements at the last build (moving walls count in the rebuild criterion).
    Near-contact list (``Config.contact_skin > 0``): c (Pn,) the Verlet slots of the pairs closer than
    r_i + r_j + contact_skin at the last refresh (first ``n_c`` entries; padding = P; Pn = P rounded
    up to whole kernel blocks), ci, cj (Pn,) their spheres; the pair histories of the ``State`` are
    then in this near order (entry k = near pair k), not in Verlet order; xc_ref (S, 3)
    the sphere centres and wall_cref (W, 3) the wall displacements at that refresh; the wall lists
    are then refreshed with it (entries within r + contact_skin of the wall). n_body_pairs: body pairs
    found at the last build by the body-level broad phase (0 with the sphere-level one).
    """

    i: object
    j: object
    n_pairs: object
    max_cell: object
    overflow: object
    x_ref: object
    n_builds: object
    wall_idx: object
    wall_n: object
    wall_ref: object
    c: object
    ci: object
    cj: object
    n_c: object
    xc_ref: object
    wall_cref: object
    n_body_pairs: object



HALF_STENCIL = np.array([(0, 0, 0)] + [o for o in itertools.product((-1, 0, 1), repeat=3)
                                          if o > (0, 0, 0)], dtype=np.int32)  # 14 offsets


def cell_coords(x, lower, cell_size, shape):
    """Integer cell coordinates (S, 3) of points x (S, 3) m in the grid (lower corner m, cubic cells of
    edge cell_size m, shape cells per axis); points outside are clamped into the border cells."""
    ijk = jnp.floor((x - jnp.asarray(lower, x.dtype)) / cell_size).astype(jnp.int32)
    return jnp.clip(ijk, 0, jnp.asarray(shape, jnp.int32) - 1)


def _cell_table(x, radius, body, lower, cell_size, shape, skin):
    """Spheres of one copy binned in the cell grid: cell coordinates ijk (S, 3), first slot ``start``
    (C,) and occupancy ``count`` (C,) of every cell, and one row per sphere in cell order (S, 6): x, y, z
    (m), r + skin/2 (m), body, index (as floats): ONE row gather per candidate (XLA's CPU gathers cost
    per index, not per byte)."""
    nx, ny, nz = shape
    ijk = cell_coords(x, lower, cell_size, shape)
    cid = (ijk[:, 0] * ny + ijk[:, 1]) * nz + ijk[:, 2]
    order = jnp.argsort(cid).astype(jnp.int32)
    # occupancy by a scatter-add and the first slot of each cell by an exclusive cumsum (8x cheaper
    # on XLA CPU than two searchsorted over all cells)
    count = jnp.zeros(nx * ny * nz, jnp.int32).at[cid].add(1)
    start = jnp.cumsum(count, dtype=jnp.int32) - count
    ii = jnp.arange(x.shape[0], dtype=jnp.int32)
    table = jnp.concatenate([x, (radius + 0.5 * skin)[:, None], body[:, None].astype(x.dtype),
                             ii[:, None].astype(x.dtype)], axis=1)[order]
    return ijk, start, count, table


def _compact_keys(keys, fill, ok, row_keys, tri, capacity):
    """Write ``row_keys`` (R, M) where ``ok`` (R, M) into ``keys`` (capacity,) from slot ``fill`` on, row by
    row. The slot of each kept entry is its row's offset (a cumsum over R) + its rank within the row (a
    small triangular matmul with ``tri`` (M, M)); a cumsum over all R x M entries is slow on XLA CPU.
    Returns (keys, new fill)."""
    okv = ok.astype(tri.dtype)
    cnt = jnp.sum(ok, axis=1, dtype=jnp.int32)
    first = fill + jnp.cumsum(cnt, dtype=jnp.int32) - cnt
    rank = (okv @ tri).astype(jnp.int32)  # number kept in columns <= k
    pos = jnp.where(ok, first[:, None] + rank - 1, capacity)
    keys = keys.at[pos.ravel()].set(row_keys.ravel(), mode="drop")
    return keys, fill + jnp.sum(cnt, dtype=jnp.int32)


def _store_kept(keys, fill, ok, jj, tri, capacity):
    """Write the pair keys min(i, j) S + max(i, j) of the kept candidates ``ok`` (S, M) (sphere i = row,
    candidate jj (S, M)) into ``keys`` (capacity,) from slot ``fill`` on (:func:`_compact_keys`).
    Returns (keys, new fill)."""
    S = ok.shape[0]
    ii = jnp.arange(S, dtype=jnp.int32)
    a = jnp.minimum(ii[:, None], jj)
    b = jnp.maximum(ii[:, None], jj)
    return _compact_keys(keys, fill, ok, a * S + b, tri, capacity)


def _gather_kept(ok, a, b, S, capacity):
    """The keys (a k + i) S + (b k + l) of the kept sphere pairs ``ok`` (R, k, k) of the body pairs (a, b)
    (R,), compacted into (capacity,) (padding S * S; any order), and their number (may exceed the
    capacity). No scatter over the R k k entries (slow on XLA CPU): output slot t finds its body pair
    by a binary search in the running count of kept pairs per body pair, then its sphere i and sphere
    l by counting within that pair's k x k block (two short cumsums)."""
    R, k, _ = ok.shape
    per_i = jnp.sum(ok, axis=2, dtype=jnp.int32)  # (R, k) kept per sphere i of body a
    cnt = jnp.sum(per_i, axis=1, dtype=jnp.int32)
    row_end = jnp.cumsum(cnt, dtype=jnp.int32)  # inclusive
    t = jnp.arange(capacity, dtype=jnp.int32)
    row = jnp.minimum(jnp.searchsorted(row_end, t, side="right"), R - 1)
    rank = t - (row_end[row] - cnt[row])  # 0-based rank of slot t within its body pair
    ci = jnp.cumsum(per_i[row], axis=1, dtype=jnp.int32)  # (capacity, k)
    i_loc = jnp.minimum(jnp.sum(ci <= rank[:, None], axis=1, dtype=jnp.int32), k - 1)
    rank_l = rank - jnp.take_along_axis(ci, i_loc[:, None], axis=1)[:, 0] + per_i[row, i_loc]
    cl = jnp.cumsum(ok[row, i_loc].astype(jnp.int32), axis=1)  # (capacity, k)
    l_loc = jnp.minimum(jnp.sum(cl <= rank_l[:, None], axis=1, dtype=jnp.int32), k - 1)
    n = row_end[-1]
    key = (a[row] * k + i_loc) * S + b[row] * k + l_loc
    return jnp.where(t < n, key, S * S), n


def _sorted_pairs(keys, S):
    """Sorted pair keys (capacity,) -> (i, j); padding (key S * S) -> i = j = 0."""
    keys = jnp.sort(keys)
    valid = keys < S * S
    return jnp.where(valid, keys // S, 0), jnp.where(valid, keys % S, 0)


def build_pairs(x, radius, body, *, lower, cell_size, shape, max_per_cell, skin, capacity):
    """Build the half pair list of one copy. Returns (i, j, n_pairs, max_cell).

    x (S, 3) m, radius (S,) m, body (S,) int; the static grid (lower corner m, cell_size m, shape),
    max_per_cell and capacity (ints), skin (m). i, j (capacity,) int32 sorted by key; padding slots hold
    i = j = 0 and lie at indices >= min(n_pairs, capacity); n_pairs the true count (may exceed the
    capacity), max_cell the fullest cell's occupancy.
    """
    S = x.shape[0]
    _, ny, nz = shape
    ijk, start, count, table = _cell_table(x, radius, body, lower, cell_size, shape, skin)
    M = max_per_cell
    kk = jnp.arange(M, dtype=jnp.int32)
    ii = jnp.arange(S, dtype=jnp.int32)
    shape_a = jnp.asarray(shape, jnp.int32)
    own_r = radius + 0.5 * skin
    own_b = body.astype(x.dtype)
    tri = jnp.triu(jnp.ones((M, M), x.dtype))  # tri[k, l] = 1 for k <= l

    def scan_offset(carry, off):
        """Candidates in the cell at offset ``off`` of every sphere's cell, kept ones stored."""
        keys, fill = carry
        nb = ijk + off[None, :]
        inside = jnp.all((nb >= 0) & (nb < shape_a[None, :]), axis=1)
        ncid = (nb[:, 0] * ny + nb[:, 1]) * nz + nb[:, 2]
        ncid = jnp.where(inside, ncid, 0)
        slot = start[ncid][:, None] + kk[None, :]
        ok = inside[:, None] & (kk[None, :] < count[ncid][:, None])
        rows = table[jnp.clip(slot, 0, S - 1)]  # (S, M, 6)
        jj = rows[..., 5].astype(jnp.int32)
        own = jnp.all(off == 0)
        ok = ok & jnp.where(own, jj > ii[:, None], True)
        ok = ok & (rows[..., 4] != own_b[:, None])
        d = rows[..., :3] - x[:, None, :]
        cut = own_r[:, None] + rows[..., 3]
        ok = ok & (dot3(d, d) < cut * cut)
        return _store_kept(keys, fill, ok, jj, tri, capacity), None

    init = (jnp.full(capacity, S * S, jnp.int32), jnp.int32(0))
    (keys, n_pairs), _ = jax.lax.scan(scan_offset, init, jnp.asarray(HALF_STENCIL))
    pi, pj = _sorted_pairs(keys, S)
    return pi, pj, n_pairs, jnp.max(count)


#: relative margin on the skin of the body-level search, so float rounding in the triangle inequality
#: |X_a - X_b| <= (R_a - r_i) + |x_i - x_j| + (R_b - r_j) can never drop a sphere pair
BODY_SKIN_MARGIN = 1e-3


def body_radii(sphere_offset, sphere_radius, k: int):
    """Bounding radius (N,) m of every body of ``k`` contiguous spheres: max over its spheres of the
    distance of the sphere centre from the body centre + the sphere radius (body frame: rigid)."""
    reach = jnp.sqrt(dot3(sphere_offset, sphere_offset)) + sphere_radius
    return jnp.max(reach.reshape(-1, k), axis=1)


def build_pairs_by_body(x, radius, body_pos, body_radius, *, lower, cell_size, shape, max_per_cell, skin,
                        body_capacity, capacity):
    """The same half list as :func:`build_pairs`, found through the bodies (clump-level broad phase).

    Every body has the same number k = S / N of contiguous spheres (sphere s belongs to body s // k).
    First the body pairs whose bounding spheres (``body_radius`` (N,) m about ``body_pos`` (N, 3) m) lie
    within the skin (x (1 + BODY_SKIN_MARGIN)) of each other: :func:`build_pairs` over the N bodies in
    the grid (lower, cell_size >= 2 R_max + skin, shape; ``max_per_cell`` bodies per cell), at most
    ``body_capacity`` pairs. Then the k x k sphere pairs of every body pair, kept when
    |x_i - x_j| < r_i + r_j + skin (the same test, in the same arithmetic, as :func:`build_pairs`:
    the list is identical), compacted into ``capacity`` slots sorted by key i * S + j.

    Returns (i, j, n_pairs, max_cell, n_body_pairs): as :func:`build_pairs` (max_cell: bodies in the
    fullest cell) and the true number of body pairs (may exceed ``body_capacity``: overflow).
    """
    S, N = x.shape[0], body_pos.shape[0]
    k = S // N
    bskin = skin * (1.0 + BODY_SKIN_MARGIN)
    a, b, n_b, max_cell = build_pairs(body_pos, body_radius, jnp.arange(N, dtype=jnp.int32), lower=lower,
                                      cell_size=cell_size, shape=shape, max_per_cell=max_per_cell, skin=bskin,
                                      capacity=body_capacity)
    valid = jnp.arange(body_capacity) < jnp.minimum(n_b, body_capacity)
    xr = x.reshape(N, k, 3)
    own_r = (radius + 0.5 * skin).reshape(N, k)
    d = xr[b][:, None, :, :] - xr[a][:, :, None, :]  # (Pb, k, k, 3): x_j - x_i
    cut = own_r[a][:, :, None] + own_r[b][:, None, :]
    ok = valid[:, None, None] & (dot3(d, d) < cut * cut)
    keys, n_pairs = _gather_kept(ok, a, b, S, capacity)
    pi, pj = _sorted_pairs(keys, S)
    return pi, pj, n_pairs, max_cell, n_b


def uniform_clumps(sphere_body) -> int:
    """k if the spheres belong to bodies of k > 1 contiguous spheres each (sphere s in body s // k), else 0
    (numpy, static: decides whether the body-level broad phase applies)."""
    sb = np.asarray(sphere_body).reshape(-1)
    n = int(sb.max()) + 1 if sb.size else 0
    if n == 0 or sb.size % n:
        return 0
    k = sb.size // n
    return k if k > 1 and np.array_equal(sb, np.arange(sb.size) // k) else 0


def count_pairs_numpy(x, radius, body, skin):
    """Number of listable pairs (different bodies, within r_i + r_j + skin) of one copy, with
    scipy's cKDTree: used to size the pair capacity before compiling."""
    from scipy.spatial import cKDTree

    x = np.asarray(x, float)
    r = np.asarray(radius, float)
    b = np.asarray(body)
    pairs = cKDTree(x).query_pairs(2 * r.max() + skin, output_type="ndarray")
    if len(pairs) == 0:
        return 0
    i, j = pairs[:, 0], pairs[:, 1]
    d = np.linalg.norm(x[i] - x[j], axis=1)
    return int(np.sum((b[i] != b[j]) & (d < r[i] + r[j] + skin)))


def max_cell_numpy(x, lower, cell_size, shape):
    """Largest cell occupancy of one copy (numpy), to size ``max_per_cell`` before compiling."""
    ijk = np.clip(np.floor((np.asarray(x) - np.asarray(lower)) / cell_size).astype(int), 0, np.asarray(shape) - 1)
    cid = (ijk[:, 0] * shape[1] + ijk[:, 1]) * shape[2] + ijk[:, 2]
    return int(np.bincount(cid).max())


def build_wall_lists(walls, wall_offset, x, radius, skin, capacity, compact=None):
    """Per-wall candidate lists: the spheres closer to wall w than r + skin (one copy).

    Returns idx (W, capacity) int32 (sorted; padding = S), n (W,) int32 true counts (may exceed
    the capacity: overflow), and in_list (W, S) bool. ``capacity`` >= S can never overflow.
    ``compact`` (cand (W, S), capacity) -> the same three, e.g. the native loop
    (:func:`jaxdem.physics.native.wall_lists`); default the JAX compaction below.
    """
    from .walls import wall_geometry

    S = x.shape[0]
    delta, _, _ = wall_geometry(walls, wall_offset, x, radius)  # (W, S)
    cand = delta > -skin
    if compact is not None:
        return compact(cand, capacity)
    n = jnp.sum(cand, axis=1, dtype=jnp.int32)
    pos = jnp.cumsum(cand, axis=1, dtype=jnp.int32) - 1
    pos = jnp.where(cand, pos, capacity)
    W = cand.shape[0]
    rows = jnp.broadcast_to(jnp.arange(W, dtype=jnp.int32)[:, None], cand.shape)
    sph = jnp.broadcast_to(jnp.arange(S, dtype=jnp.int32)[None, :], cand.shape)
    idx = jnp.full((W, capacity), S, jnp.int32).at[rows, pos].set(sph, mode="drop")
    in_list = cand & (pos < capacity)
    return idx, n, in_list


def contact_list(x, radius, i, j, n_pairs, contact_skin):
    """Near-contact list of one copy: the slots of the listed pairs closer than r_i + r_j +
    ``contact_skin`` (compacted to the front, padding = P) and their number.

    The Verlet list (skin) says which pairs may touch before the next build; this list says which
    may touch before the next refresh (when a sphere has moved contact_skin / 2), so the contact
    kernel runs over it instead of every Verlet slot.
    """
    P = i.shape[0]
    valid = jnp.arange(P) < n_pairs
    d = x[j] - x[i]
    cut = radius[i] + radius[j] + contact_skin
    near = valid & (dot3(d, d) < cut * cut)
    (c,) = jnp.nonzero(near, size=P, fill_value=P)
    return c.astype(jnp.int32), jnp.sum(near, dtype=jnp.int32)


def pair_keys(i, j, n_pairs, n_spheres):
    """Sorted keys i * S + j of a list; padding slots get the sentinel S * S."""
    valid = jnp.arange(i.shape[0]) < n_pairs
    return jnp.where(valid, i * n_spheres + j, n_spheres * n_spheres)


def remap_history(old_keys, new_keys, sentinel, *hists):
    """Carry per-pair arrays from the old list to the new one by pair key (zeros for new pairs).

    old_keys, new_keys: sorted keys (``pair_keys``); ``sentinel`` is the padding key S * S.
    """
    idx = jnp.clip(jnp.searchsorted(old_keys, new_keys), 0, old_keys.shape[0] - 1)
    match = (old_keys[idx] == new_keys) & (new_keys != sentinel)
    return [jnp.where(match[:, None], h[idx], jnp.zeros((), h.dtype)) for h in hists]


def grid_for_box(lower, upper, cell_size):
    """Static grid (lower corner tuple, shape tuple) covering the box [lower, upper] (m)."""
    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    if np.any(upper <= lower):
        raise ValueError(f"domain upper={upper.tolist()} must exceed lower={lower.tolist()} in every axis")
    shape = np.maximum(np.ceil((upper - lower) / cell_size).astype(int), 1)
    return tuple(float(v) for v in lower), tuple(int(v) for v in shape)
