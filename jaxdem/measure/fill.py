"""Observables of the run before the final pile: the settled fill and how it leaves the cylinder.

All lengths in metres, masses in kg, fractions dimensionless (numpy only, like the rest of
:mod:`jaxdem.measure`).

* :func:`bulk_density`: seed mass / (cylinder cross-section x fill height), the cup-and-balance bulk density
  of the settled fill.  The height is the *levelled* top of the fill (:func:`jaxdem.measure.pile.fill_level`,
  the median column top inside 0.8 of the cylinder radius), what a lab reads after levelling the cup with a
  strickle; the top of the highest seed would make one seed standing proud (a seed is 3 mm long, the
  ``reduced`` fill ~18 mm high) lower the density by up to ~15 %.
* :func:`outside_fraction`: the mass share of the seeds whose centre lies outside the cylinder's inner
  radius (the seeds that have left the cylinder's footprint).
* :func:`discharge_curve`: samples of that share against the lift height of the cylinder's bottom rim,
  interpolated onto a fixed grid of lift heights.
* :func:`discharge_height`: the lift height at which the share first reaches a given fraction of its
  FINAL value (the share of the final pile, after the rest phase).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["bulk_density", "outside_fraction", "lift_grid", "discharge_curve", "discharge_height"]


def bulk_density(mass, diameter: float, height):
    """Bulk density (kg m-3) of a fill of seeds in a vertical cylinder: ``mass / (pi diameter^2 / 4 x height)``.

    Parameters
    ----------
    mass : float or array
        Seed mass (kg) of each fill.
    diameter : float
        Inner diameter of the cylinder (m).
    height : float or array
        Fill height (m), the levelled top of the fill (see the module docstring).

    Returns
    -------
    float or array
        kg m-3 (NaN where the height is not positive).
    """
    h = np.asarray(height, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.asarray(mass, dtype=float) / (math.pi * float(diameter) ** 2 / 4.0 * h)
    return np.where(h > 0, rho, np.nan)


def outside_fraction(centres, mass, radius: float, axis=(0.0, 0.0)):
    """Mass share of the seeds whose centre lies further than ``radius`` from the vertical ``axis``.

    Parameters
    ----------
    centres : (..., N, 3) array
        Seed centres (m; a leading copy axis allowed).
    mass : (..., N) array
        Seed masses (kg; any positive weights: only ratios count).
    radius : float
        The cylinder's inner radius (m).
    axis : (float, float)
        x, y of the cylinder axis (m).

    Returns
    -------
    (...,) array
        Fraction in [0, 1].
    """
    c = np.asarray(centres, dtype=float)
    m = np.broadcast_to(np.asarray(mass, dtype=float), c.shape[:-1])
    out = np.hypot(c[..., 0] - axis[0], c[..., 1] - axis[1]) > float(radius)
    return (m * out).sum(-1) / m.sum(-1)


def lift_grid(final_height: float, step: float) -> np.ndarray:
    """The fixed lift heights ``0, step, 2 step, ...`` up to ``final_height`` (m), rounded to 1e-9 m so that
    grids of different batches share their values exactly."""
    n = int(math.floor(float(final_height) / float(step) + 1e-9))
    return np.round(np.arange(n + 1) * float(step), 9)


def discharge_curve(heights, fractions, grid) -> np.ndarray:
    """The sampled outside fraction interpolated (linearly) onto the lift heights ``grid``.

    Parameters
    ----------
    heights : (K,) array
        Lift heights of the samples (m, non-decreasing).
    fractions : (K, B) array
        Outside fraction of each copy at each sample.
    grid : (G,) array
        Lift heights (m) to interpolate at.

    Returns
    -------
    (B, G) array
        NaN at grid heights above the last sample.
    """
    h = np.asarray(heights, dtype=float)
    f = np.asarray(fractions, dtype=float).reshape(len(h), -1)
    g = np.asarray(grid, dtype=float)
    out = np.stack([np.interp(g, h, f[:, b]) for b in range(f.shape[1])])
    out[:, g > h[-1] + 1e-12] = np.nan
    return out


def discharge_height(heights, fractions, final, share: float) -> np.ndarray:
    """Lift height (m) at which the outside fraction first reaches ``share`` of its final value.

    Linear between the two samples around the first crossing; a crossing among samples at the same height
    (the rest phase, the rim held at the final lift height) gives that height.

    Parameters
    ----------
    heights : (K,) array
        Lift heights of the samples (m, non-decreasing; lift then rest).
    fractions : (K, B) array
        Outside fraction of each copy at each sample.
    final : (B,) array
        The final outside fraction (the final pile).
    share : float
        In (0, 1], e.g. 0.5 or 0.9.

    Returns
    -------
    (B,) array
        m; NaN where the final fraction is 0 (nothing left the footprint) or never reached.
    """
    h = np.asarray(heights, dtype=float)
    f = np.asarray(fractions, dtype=float).reshape(len(h), -1)
    target = float(share) * np.asarray(final, dtype=float).reshape(-1)
    out = np.full(f.shape[1], np.nan)
    for b in range(f.shape[1]):
        if not target[b] > 0:
            continue
        hit = np.flatnonzero(f[:, b] >= target[b])
        if hit.size == 0:
            continue
        i = int(hit[0])
        if i == 0 or f[i, b] == f[i - 1, b]:
            out[b] = h[i]
            continue
        w = (target[b] - f[i - 1, b]) / (f[i, b] - f[i - 1, b])
        out[b] = h[i - 1] + w * (h[i] - h[i - 1])
    return out
