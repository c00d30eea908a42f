"""Initial packings (numpy, seeded): rigid multi-sphere seeds placed one by one without overlaps inside a
vertical cylinder standing on z = 0, and the random seed of every copy of a batch (:func:`packing_seeds`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Packing", "generate_packing", "sphere_positions", "packing_seeds"]


@dataclass(frozen=True)
class Packing:
    """Initial seeds: ``positions`` (n, 3) m (centres of mass), ``quaternions`` (n, 4) scalar-first
    (w, x, y, z) body-to-world, ``scales`` (n,) size factors, ``seed`` the random seed used."""

    positions: np.ndarray
    quaternions: np.ndarray
    scales: np.ndarray
    seed: int

    @property
    def height(self) -> float:
        return float(self.positions[:, 2].max())


def _random_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q * np.sign(q[:, :1] + 1e-300)


def sphere_positions(template_offsets, positions, quaternions, scales):
    """World positions (n, k, 3) of the sub-spheres of seeds (template offsets (k, 3) in the body frame),
    numpy float64 (the physics' :func:`~jaxdem.physics.integrate.rotate`)."""
    from ..physics.integrate import rotate

    off = np.asarray(template_offsets, dtype=float)[None] * np.asarray(scales, dtype=float)[:, None, None]
    q = np.asarray(quaternions, dtype=float)[:, None, :]
    return np.asarray(positions, dtype=float)[:, None, :] + rotate(q, off, xp=np)


def _lowest_free(world, com, ok, ri, bound, placed_c, placed_r, rmax):
    """Index of the lowest candidate (by COM height) among ``ok`` whose spheres ``world`` (K, k, 3) of
    radii ``ri`` overlap no placed sphere (centres ``placed_c`` (n, 3), radii ``placed_r`` (n,)), or None.

    All candidates at once: a k-d tree of the placed spheres in the height band the candidates reach
    (their centres ``com`` +- bounding radius ``bound`` + 2 ``rmax``) gives the (candidate sphere, placed
    sphere) pairs closer than the largest r_i + r_j, and those overlap when |x_i - x_j|^2 < (r_i + r_j)^2.
    The same arithmetic and the same choice as testing the candidates one by one, lowest first, against
    every placed sphere (an overlapping pair is always in the tree's answer)."""
    from scipy.spatial import cKDTree

    order = np.nonzero(ok)[0]
    order = order[np.argsort(com[order, 2], kind="stable")]
    if order.size == 0:
        return None
    reach = bound + 2 * rmax
    zc = com[order, 2]
    band = np.nonzero((placed_c[:, 2] > zc.min() - reach) & (placed_c[:, 2] < zc.max() + reach))[0]
    if band.size == 0:
        return int(order[0])
    pcb, prb = placed_c[band], placed_r[band]
    k = world.shape[1]
    pts = world[order].reshape(-1, 3)  # (K k, 3): candidate spheres, lowest candidate first
    tree = lambda x: cKDTree(x, balanced_tree=False, compact_nodes=False)  # noqa: E731 (queried once: cheap build)
    hits = tree(pts).sparse_distance_matrix(tree(pcb), (ri.max() + prb.max()) * (1 + 1e-6), output_type="ndarray")
    sph, mm = hits["i"].astype(np.intp), hits["j"].astype(np.intp)
    d2 = np.sum((pts[sph] - pcb[mm]) ** 2, axis=-1)
    overlap = ~(d2 >= (ri[sph % k] + prb[mm]) ** 2)
    blocked = np.zeros(order.size, dtype=bool)
    blocked[sph[overlap] // k] = True
    free = np.nonzero(~blocked)[0]
    return int(order[free[0]]) if free.size else None


def generate_packing(
    n_seeds: int,
    template,
    cylinder_radius: float,
    *,
    seed: int = 0,
    size_sd: float = 0.05,
    size_range=(0.85, 1.15),
    gap: float = 0.02,
    candidates: int = 96,
) -> Packing:
    """Seeds placed one by one without overlaps inside a cylinder of ``cylinder_radius`` (m) on z = 0.

    Each seed gets a random orientation and a size scale (truncated normal, relative s.d. ``size_sd``);
    of ``candidates`` random positions in a band around the current fill level, the lowest one that
    overlaps neither placed seeds nor the walls (with a clearance of ``gap`` times the sphere radius)
    is taken; the level rises when no candidate fits.  This gives a loose random packing somewhat
    taller than the settled one (the settling phase compacts it).
    ``template`` has ``offsets`` (k, 3) and ``radii`` (k,) (m).
    """
    from ..physics.integrate import quat_to_matrix

    rng = np.random.default_rng(seed)
    off = np.asarray(template.offsets, dtype=float)
    rad = np.asarray(template.radii, dtype=float)
    if size_sd > 0:
        from scipy.stats import truncnorm

        lo, hi = size_range
        a, b = (lo - 1) / size_sd, (hi - 1) / size_sd
        scales = truncnorm.rvs(a, b, loc=1.0, scale=size_sd, size=n_seeds, random_state=rng)
    else:
        scales = np.ones(n_seeds)
    bound = float((np.linalg.norm(off, axis=1) + rad).max())
    if cylinder_radius < 1.05 * bound * max(scales.max(), 1.0):
        raise ValueError(
            f"cylinder_radius={cylinder_radius!r} m is too small for a seed of bounding radius {bound:.3g} m"
        )
    k = len(rad)
    placed_c = np.zeros((n_seeds * k, 3))  # the spheres of the seeds placed so far: the first n_placed rows
    placed_r = np.zeros(n_seeds * k)
    n_placed = 0
    pos = np.zeros((n_seeds, 3))
    quat = np.zeros((n_seeds, 4))
    level = 0.0
    rmax = float(rad.max() * scales.max() * (1 + gap))
    for i in range(n_seeds):
        s = scales[i]
        ri = rad * s * (1 + gap)
        b_i = bound * s
        tries = 0
        while True:
            q = _random_quaternions(rng, candidates)
            R = quat_to_matrix(q, xp=np)
            sub = np.einsum("nij,kj->nki", R, off * s)  # (K, k, 3) relative
            rr = (cylinder_radius - b_i) * np.sqrt(rng.uniform(0, 1, candidates))
            th = rng.uniform(0, 2 * np.pi, candidates)
            z = rng.uniform(max(0.0, level - 3.0 * b_i), level + b_i, candidates)
            c = np.c_[rr * np.cos(th), rr * np.sin(th), z]
            world = c[:, None, :] + sub
            ok = (world[..., 2] - ri[None] >= 0).all(1)
            ok &= (np.hypot(world[..., 0], world[..., 1]) + ri[None] <= cylinder_radius).all(1)
            j = _lowest_free(world, c, ok, ri, b_i, placed_c[:n_placed], placed_r[:n_placed], rmax)
            if j is not None:
                pos[i], quat[i] = c[j], q[j]
                placed_c[n_placed:n_placed + k], placed_r[n_placed:n_placed + k] = world[j], ri
                n_placed += k
                break
            tries += 1
            if tries % 3 == 0:
                level += 0.25 * b_i
            if tries > 400:
                raise RuntimeError(f"could not place seed {i} of {n_seeds}: packing generation failed")
    return Packing(pos, quat, scales, int(seed))


def packing_seeds(run_ids, replicates: int, *, seed: int = 0, packing: str = "shared") -> list:
    """Random seed of the initial packing of every copy (run i, replicate r) -> index ``i * R + r``.

    ``"shared"``: ``seed + r`` (every run uses the same R packings: common random numbers);
    ``"per_run"``: ``seed + 1000 * run_id + r`` (independent packings that do not depend on batching).
    """
    R = int(replicates)
    run_ids = np.atleast_1d(np.asarray(run_ids))
    if packing == "shared":
        return [int(seed) + r for _ in range(run_ids.size) for r in range(R)]
    if packing == "per_run":
        if R > 1000:
            raise ValueError(f"replicates={R} is out of range for packing='per_run': allowed <= 1000")
        if not np.issubdtype(run_ids.dtype, np.integer) or (run_ids < 0).any():
            raise ValueError(f"packing='per_run' needs non-negative integer run ids, got {run_ids.tolist()[:5]}")
        return [int(seed) + 1000 * int(i) + r for i in run_ids for r in range(R)]
    raise ValueError(f"packing={packing!r} is not known: allowed 'shared' or 'per_run'")
