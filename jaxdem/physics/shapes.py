"""Multi-sphere (clump) templates and the mass properties of a union of overlapping spheres.

A template is a rigid set of spheres in the body frame, centred on the centre of mass of the
UNION of the spheres (overlaps counted once) and rotated to its principal axes, so the body
inertia tensor is diagonal. Mass properties are per unit density (volume in m^3, inertia in
m^5); multiply by the density (kg/m^3) to get kg and kg m^2.

Integration of the union (``union_mass_properties``): on a regular (x, y) grid of columns the
union of the spheres' chords along z is merged exactly and the moments int 1, z, z^2 dz of each
column are analytic; the (x, y) integral is a midpoint rule. With the default 400 x 400 columns
the relative error of volume and inertia is ~1e-5 (checked against Monte Carlo in the tests).
"""
from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np


def union_mass_properties(centers, radii, resolution: int = 400):
    """Volume (m^3), centre of mass (3,) (m) and inertia tensor about the COM per unit density
    (3, 3) (m^5) of the union of spheres ``centers`` (k, 3), ``radii`` (k,)."""
    c = np.asarray(centers, dtype=float).reshape(-1, 3)
    r = np.asarray(radii, dtype=float).reshape(-1)
    if c.shape[0] != r.shape[0] or np.any(r <= 0):
        raise ValueError("centers must be (k, 3) and radii (k,) positive")
    if c.shape[0] == 1:
        v = 4.0 / 3.0 * math.pi * r[0] ** 3
        return v, c[0].copy(), np.eye(3) * 0.4 * v * r[0] ** 2
    lo = (c - r[:, None]).min(0)
    hi = (c + r[:, None]).max(0)
    n = int(resolution)
    hx, hy = (hi[0] - lo[0]) / n, (hi[1] - lo[1]) / n
    xs = lo[0] + hx * (np.arange(n) + 0.5)
    ys = lo[1] + hy * (np.arange(n) + 0.5)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    X, Y = X.ravel(), Y.ravel()
    rho2 = (X[:, None] - c[None, :, 0]) ** 2 + (Y[:, None] - c[None, :, 1]) ** 2  # (C, k)
    h = np.sqrt(np.maximum(r[None, :] ** 2 - rho2, 0.0))
    has = r[None, :] ** 2 > rho2
    a = np.where(has, c[None, :, 2] - h, np.inf)
    b = np.where(has, c[None, :, 2] + h, -np.inf)
    order = np.argsort(a, axis=1)
    a = np.take_along_axis(a, order, 1)
    b = np.take_along_axis(b, order, 1)
    run = np.maximum.accumulate(b, axis=1)
    prev = np.concatenate([np.full((a.shape[0], 1), -np.inf), run[:, :-1]], axis=1)
    lo_eff = np.maximum(a, prev)
    ok = np.isfinite(a) & (b > lo_eff)
    lo_eff = np.where(ok, lo_eff, 0.0)
    hi_eff = np.where(ok, b, 0.0)
    m0 = (hi_eff - lo_eff).sum(1)
    m1 = ((hi_eff**2 - lo_eff**2) / 2).sum(1)
    m2 = ((hi_eff**3 - lo_eff**3) / 3).sum(1)
    dA = hx * hy
    vol = m0.sum() * dA
    com = np.array([(X * m0).sum(), (Y * m0).sum(), m1.sum()]) * dA / vol
    sxx = (X * X * m0).sum() * dA
    syy = (Y * Y * m0).sum() * dA
    szz = m2.sum() * dA
    sxy = (X * Y * m0).sum() * dA
    sxz = (X * m1).sum() * dA
    syz = (Y * m1).sum() * dA
    S = np.array([[sxx, sxy, sxz], [sxy, syy, syz], [sxz, syz, szz]]) - vol * np.outer(com, com)
    inertia = np.trace(S) * np.eye(3) - S
    return vol, com, inertia


def monte_carlo_mass_properties(centers, radii, n_samples: int = 2_000_000, seed: int = 0):
    """Monte Carlo estimate of (volume, com, inertia per unit density) of a union of spheres;
    an independent check of :func:`union_mass_properties`."""
    c = np.asarray(centers, dtype=float).reshape(-1, 3)
    r = np.asarray(radii, dtype=float).reshape(-1)
    lo = (c - r[:, None]).min(0)
    hi = (c + r[:, None]).max(0)
    rng = np.random.default_rng(seed)
    p = lo + (hi - lo) * rng.random((n_samples, 3))
    inside = np.zeros(n_samples, bool)
    for ci, ri in zip(c, r):
        inside |= ((p - ci) ** 2).sum(1) <= ri * ri
    q = p[inside]
    box = np.prod(hi - lo)
    vol = box * inside.mean()
    com = q.mean(0)
    d = q - com
    S = d.T @ d / n_samples * box
    return vol, com, np.trace(S) * np.eye(3) - S


@dataclasses.dataclass(frozen=True)
class ClumpTemplate:
    """A rigid multi-sphere particle in its principal body frame (SI units).

    offsets (k, 3) m: sphere centres relative to the COM; radii (k,) m; volume m^3 of the union;
    inertia (3,) m^5: principal moments per unit density (diagonal body inertia).
    """

    offsets: np.ndarray
    radii: np.ndarray
    volume: float
    inertia: np.ndarray
    name: str = "clump"

    @classmethod
    def from_spheres(cls, centers, radii, name: str = "clump", resolution: int = 400):
        """Build a template from spheres in any frame: shifts to the union's COM and rotates to
        the principal axes (eigenvectors ordered by ascending moment, right-handed)."""
        c = np.asarray(centers, dtype=float).reshape(-1, 3)
        r = np.asarray(radii, dtype=float).reshape(-1)
        vol, com, inertia = union_mass_properties(c, r, resolution)
        w, v = np.linalg.eigh(inertia)
        if np.linalg.det(v) < 0:
            v[:, 2] *= -1
        offsets = (c - com) @ v
        return cls(offsets=offsets, radii=r.copy(), volume=float(vol), inertia=w, name=name)

    @property
    def n_spheres(self) -> int:
        return int(self.radii.shape[0])

    def mass(self, density):
        """Mass (kg) at ``density`` (kg/m^3)."""
        return self.volume * density

    @property
    def extent(self):
        """(length, width, thickness) m: the bounding box of the union along the body axes."""
        lo = (self.offsets - self.radii[:, None]).min(0)
        hi = (self.offsets + self.radii[:, None]).max(0)
        return tuple(np.sort(hi - lo)[::-1])

    @property
    def bounding_radius(self) -> float:
        """Largest distance (m) from the COM to the union's surface."""
        return float((np.linalg.norm(self.offsets, axis=1) + self.radii).max())

    def scaled(self, scale: float) -> "ClumpTemplate":
        """The same shape scaled by ``scale`` (lengths x s, volume x s^3, inertia x s^5)."""
        s = float(scale)
        return ClumpTemplate(self.offsets * s, self.radii * s, self.volume * s**3, self.inertia * s**5, self.name)


def sphere(radius: float) -> ClumpTemplate:
    """A single sphere of ``radius`` (m) as a one-sphere template."""
    if radius <= 0:
        raise ValueError(f"radius={radius!r} is out of range: allowed > 0 m")
    v = 4.0 / 3.0 * math.pi * radius**3
    return ClumpTemplate(np.zeros((1, 3)), np.array([float(radius)]), v, np.full(3, 0.4 * v * radius**2), "sphere")


@functools.lru_cache(maxsize=16)
def green_onion_seed(length=3.08e-3, width=2.02e-3, thickness=1.23e-3, peripheral_radius=None,
                     target_volume=2.49e-6 / 1085.0, resolution: int = 300) -> ClumpTemplate:
    """The nine-sphere 'peltate' green onion seed (Tao et al. 2023 measured 3.08 x 2.02 x 1.23 mm).

    Construction (documented choice): one central sphere of diameter ``thickness`` at the origin
    and eight equal rim spheres of radius r_p on an ellipse at 0, 45, ..., 315 degrees, centres at
    semi-axes (length/2 - r_p, width/2 - r_p), alternately shifted down and up by
    thickness/2 - r_p (even positions touch the lower face, odd ones the upper face). So the
    bounding box is exactly length x width x thickness and each flat face is carried by the
    central sphere and four rim spheres: the seed lies flat and stably on either face (a single
    thick central sphere at the COM would make it balance like a ball) and its surface is
    irregular. r_p is chosen (bisection) so the union volume equals ``target_volume`` (default:
    the measured 2.49 mg per seed at 1085 kg/m^3 = 2.295 mm^3), unless ``peripheral_radius`` is
    given. The template is rotated to its principal axes (x: length, y: width, z: thickness).
    Check ``.volume`` and ``.extent`` of the result. The result is cached (same arguments, same
    object): do not modify its arrays.
    """
    t2 = thickness / 2

    def build(rp):
        a, b = length / 2 - rp, width / 2 - rp
        ang = np.deg2rad(np.arange(8) * 45.0)
        zs = (t2 - rp) * np.where(np.arange(8) % 2 == 0, -1.0, 1.0)
        c = np.vstack([[0.0, 0.0, 0.0], np.c_[a * np.cos(ang), b * np.sin(ang), zs]])
        r = np.r_[t2, np.full(8, rp)]
        return c, r

    if peripheral_radius is None:
        lo, hi = 0.2 * t2, t2
        vlo = union_mass_properties(*build(lo), resolution)[0]
        vhi = union_mass_properties(*build(hi), resolution)[0]
        if not vlo <= target_volume <= vhi:
            raise ValueError(f"target_volume={target_volume!r} m^3 is out of range for this construction: "
                             f"allowed [{vlo:.4g}, {vhi:.4g}] m^3")
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if union_mass_properties(*build(mid), resolution)[0] < target_volume:
                lo = mid
            else:
                hi = mid
        peripheral_radius = 0.5 * (lo + hi)
    c, r = build(peripheral_radius)
    return ClumpTemplate.from_spheres(c, r, name="green_onion_seed_9", resolution=resolution)


def size_scales(n: int, sd: float = 0.05, lower: float = 0.85, upper: float = 1.15, seed: int = 0) -> np.ndarray:
    """Per-particle size scale factors (dimensionless, mean 1) from a normal distribution of
    relative standard deviation ``sd`` truncated to [lower, upper]; seeded (numpy default_rng)."""
    from scipy.stats import truncnorm

    if sd <= 0:
        raise ValueError(f"sd={sd!r} is out of range: allowed > 0")
    if not lower < 1 < upper:
        raise ValueError(f"lower={lower!r}, upper={upper!r}: need lower < 1 < upper")
    a, b = (lower - 1) / sd, (upper - 1) / sd
    return truncnorm.rvs(a, b, loc=1.0, scale=sd, size=n, random_state=np.random.default_rng(seed))
