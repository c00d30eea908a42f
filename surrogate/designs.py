"""Experimental designs as xarray Datasets, in coded and natural units.

Every design is a Dataset with dims ``run`` and ``factor``:

* ``coded (run, factor)``: coded levels, -1/+1 at each factor's low/high, 0 at the centre;
* ``natural (run, factor)``: the same settings in the factors' own (natural) units;
* coordinates ``factor`` (names), ``low``/``high``/``units`` (per factor), ``std_order``
  (per run: position in the standard, un-randomised order) and ``centre_point`` (bool);
* attrs ``design`` (kind), ``randomized``, ``seed`` (the seed actually used) and ``generator``.

``plackett_burman``, ``box_behnken`` and ``latin_hypercube`` use pyDOE3 (``pbdesign``, ``bbdesign``,
``lhs``).  Run
order is randomised with :func:`numpy.random.default_rng` from ``seed``; when ``seed`` is
None a fresh seed is drawn and recorded in ``attrs['seed']``.  Designs are defined by
their *set* of rows, not by their order.

Steepest-ascent paths (no randomisation; ``run`` = step number from 1):

* :func:`steepest_ascent_path`: the equal coded steps used by Tao et al. (2023) Table 4,
  every factor moving linearly from its low to its high level (or the reverse).
* :func:`steepest_path_from_gradient`: the classical path of steepest ascent/descent,
  ``x_t = x0 + t * step * g / |g|`` along a fitted first-order gradient ``g`` (coded
  units), or with Box-Wilson step scaling so that one *base* factor moves ``step`` coded
  units per step.  With ``target`` (and the predicted response at ``x0``) the direction is
  chosen towards the target.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import xarray as xr

from .coding import Factor, to_natural

__all__ = ["plackett_burman", "box_behnken", "latin_hypercube", "steepest_ascent_path", "steepest_path_from_gradient",
           "design_dataset", "design_table", "dummy_factors", "rows_as_set"]


def dummy_factors(n: int, prefix: str = "dummy_") -> list[Factor]:
    """``n`` dummy (virtual) factors with coded levels -1/+1, named ``dummy_1``..."""
    return [Factor(f"{prefix}{i + 1}", -1.0, 1.0, "-") for i in range(n)]


def _resolve_seed(seed):
    if seed is None:
        seed = int(np.random.SeedSequence().generate_state(1)[0])
    return int(seed)


def design_dataset(coded, factors: Sequence[Factor], *, design: str, randomize: bool = True, seed=None,
                   generator: str = "") -> xr.Dataset:
    """Wrap a coded design matrix ``(n, k)`` as a design Dataset (see module docstring)."""
    factors = list(factors)
    coded = np.asarray(coded, dtype=float)
    n = coded.shape[0]
    std = np.arange(1, n + 1)
    used_seed = None
    if randomize:
        used_seed = _resolve_seed(seed)
        perm = np.random.default_rng(used_seed).permutation(n)
        coded, std = coded[perm], std[perm]
    nat = to_natural(coded, factors)
    ds = xr.Dataset(
        {"coded": (("run", "factor"), coded), "natural": (("run", "factor"), nat)},
        coords={"run": np.arange(1, n + 1), "factor": [f.name for f in factors],
                "low": ("factor", [f.low for f in factors]), "high": ("factor", [f.high for f in factors]),
                "units": ("factor", [f.units for f in factors]), "std_order": ("run", std),
                "centre_point": ("run", np.all(np.abs(coded) < 1e-12, axis=1))},
    )
    ds["coded"].attrs.update(units="1", description="coded level: -1 = low, +1 = high, 0 = centre")
    ds["natural"].attrs.update(description="natural value in each factor's own units (coord 'units')")
    ds["run"].attrs["description"] = "run order (randomised when attrs['randomized'] is 1)"
    ds.attrs.update(design=design, randomized=int(bool(randomize)), generator=generator)
    ds.attrs["seed"] = -1 if used_seed is None else used_seed
    return ds


def _check_factors(factors, min_k: int, what: str) -> list[Factor]:
    factors = list(factors)
    for f in factors:
        if not isinstance(f, Factor):
            raise TypeError(f"factors must be surrogate.coding.Factor, got {type(f).__name__}")
    if len(factors) < min_k:
        raise ValueError(f"a {what} needs at least {min_k} factors, got {len(factors)}")
    names = [f.name for f in factors]
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate factor names: {names}")
    return factors


def plackett_burman(factors: Sequence[Factor], *, n_center: int = 0, n_dummy: int = 0, n_runs: int | None = None,
                    randomize: bool = True, seed=None) -> xr.Dataset:
    """Plackett-Burman screening design (pyDOE3 ``pbdesign``) plus ``n_center`` centre points.

    Runs = ``n_runs`` (a multiple of 4 above the number of columns, e.g. 12 for up to 11
    columns) or by default the smallest such multiple.  ``n_dummy`` dummy factors
    (``dummy_1``...) are appended to ``factors``; they estimate error, as S10/S11 in Tao et
    al. (2023).
    """
    from pyDOE3 import pbdesign

    if n_center < 0 or n_dummy < 0:
        raise ValueError(f"n_center and n_dummy must be >= 0, got {n_center}, {n_dummy}")
    factors = _check_factors(list(factors) + dummy_factors(n_dummy), 2, "Plackett-Burman design")
    k = len(factors)
    if n_runs is not None:
        if int(n_runs) != n_runs or n_runs % 4 or n_runs <= k:
            raise ValueError(f"n_runs must be a multiple of 4 larger than the {k} columns, got {n_runs}")
        coded = np.asarray(pbdesign(int(n_runs) - 1), dtype=float)[:, :k]
        if coded.shape[0] != n_runs:
            raise ValueError(f"pyDOE3 has no {n_runs}-run Plackett-Burman design")
    else:
        coded = np.asarray(pbdesign(k), dtype=float)
    coded = np.vstack([coded, np.zeros((n_center, len(factors)))])
    return design_dataset(coded, factors, design="plackett_burman", randomize=randomize, seed=seed,
                          generator="pyDOE3.pbdesign")


def box_behnken(factors: Sequence[Factor], *, n_center: int = 5, randomize: bool = True, seed=None) -> xr.Dataset:
    """Box-Behnken design (pyDOE3 ``bbdesign``) for 3 or more factors with ``n_center`` centre points."""
    from pyDOE3 import bbdesign

    factors = _check_factors(factors, 3, "Box-Behnken design")
    if n_center < 0:
        raise ValueError(f"n_center must be >= 0, got {n_center}")
    coded = np.asarray(bbdesign(len(factors), center=max(n_center, 0)), dtype=float)
    if n_center == 0:
        coded = coded[~np.all(coded == 0, axis=1)]
    return design_dataset(coded, factors, design="box_behnken", randomize=randomize, seed=seed,
                          generator="pyDOE3.bbdesign")


def latin_hypercube(factors: Sequence[Factor], n_runs: int, *, criterion: str = "maximin", seed=None) -> xr.Dataset:
    """Latin hypercube of ``n_runs`` points over the box (pyDOE3 ``lhs``; ``criterion`` as pyDOE3:
    ``maximin``, ``center``, ``centermaximin``, ``correlation`` or ``None``), seeded; not randomised further."""
    from pyDOE3 import lhs

    factors = _check_factors(factors, 1, "Latin hypercube")
    if int(n_runs) != n_runs or n_runs < 2:
        raise ValueError(f"n_runs must be an integer >= 2, got {n_runs}")
    used_seed = _resolve_seed(seed)
    u = np.asarray(lhs(len(factors), samples=int(n_runs), criterion=criterion, seed=used_seed), dtype=float)
    ds = design_dataset(2.0 * u - 1.0, factors, design="latin_hypercube", randomize=False,
                        generator=f"pyDOE3.lhs(criterion={criterion!r})")
    ds.attrs["seed"] = used_seed
    return ds


def _path_dataset(coded, factors, design, **attrs) -> xr.Dataset:
    ds = design_dataset(coded, factors, design=design, randomize=False)
    ds["run"].attrs["description"] = "step along the path, from 1 (not randomised)"
    ds.attrs.update(attrs)
    return ds


def steepest_ascent_path(factors: Sequence[Factor], n_steps: int = 6, *, directions: Sequence[int] | None = None
                         ) -> xr.Dataset:
    """Equal coded steps from each factor's low to its high level (Tao et al. 2023, Table 4).

    Step ``t`` (run ``t + 1``, ``t = 0..n_steps-1``) has coded level
    ``-1 + 2 t / (n_steps - 1)`` for factors with direction +1, and the mirror image for
    direction -1 (e.g. a factor whose screening effect is negative).
    """
    factors = _check_factors(factors, 1, "steepest-ascent path")
    if int(n_steps) < 2:
        raise ValueError(f"n_steps must be >= 2, got {n_steps}")
    d = np.ones(len(factors)) if directions is None else np.asarray(directions, dtype=float)
    if d.shape != (len(factors),) or not np.all(np.isin(d, (-1, 1))):
        raise ValueError(f"directions must be one of +1/-1 per factor, got {directions!r}")
    t = np.linspace(-1.0, 1.0, int(n_steps))
    coded = t[:, None] * d[None, :]
    return _path_dataset(coded, factors, "steepest_ascent_equal_steps")


def steepest_path_from_gradient(gradient, factors: Sequence[Factor], *, n_steps: int = 6, step: float = 0.5,
                                origin=None, direction: str = "ascent", base_factor: str | None = None,
                                target: float | None = None, predicted_at_origin: float | None = None,
                                clip: bool = False) -> xr.Dataset:
    """Path of steepest ascent (or descent) along a first-order gradient in *coded* units.

    ``gradient``: the fitted first-order coefficients ``b_i`` (coded units; for a
    screening fit, half the main effects).  Step ``t`` (``t = 0..n_steps-1``, run t + 1)
    is ``origin + t * s * u`` with ``u = +/- g / |g|`` and ``s = step`` coded units of
    path length, or, with ``base_factor``, ``u = +/- g / |g_base|`` so that that factor
    moves exactly ``step`` coded units per step (Box-Wilson / Montgomery convention).
    ``direction`` is ``"ascent"`` or ``"descent"``; with ``target`` and
    ``predicted_at_origin`` it is chosen automatically (ascent if the target is above the
    prediction).  ``clip=True`` stops the path at the edge of the coded box [-1, 1].
    """
    factors = _check_factors(factors, 1, "steepest-ascent path")
    g = np.asarray(gradient, dtype=float).ravel()
    k = len(factors)
    if g.shape != (k,) or not np.all(np.isfinite(g)):
        raise ValueError(f"gradient must be {k} finite numbers (one per factor), got {gradient!r}")
    if not np.any(g != 0):
        raise ValueError("gradient is zero: no direction of steepest ascent")
    if int(n_steps) < 1 or not (np.isfinite(step) and step > 0):
        raise ValueError(f"n_steps must be >= 1 and step > 0, got {n_steps}, {step}")
    if target is not None:
        if predicted_at_origin is None:
            raise ValueError("target needs predicted_at_origin (the model's prediction at the origin)")
        direction = "ascent" if float(target) >= float(predicted_at_origin) else "descent"
    if direction not in ("ascent", "descent"):
        raise ValueError(f"direction must be 'ascent' or 'descent', got {direction!r}")
    sign = 1.0 if direction == "ascent" else -1.0
    x0 = np.zeros(k) if origin is None else np.asarray(origin, dtype=float).ravel()
    if x0.shape != (k,):
        raise ValueError(f"origin must have {k} coded values, got {origin!r}")
    if base_factor is not None:
        names = [f.name for f in factors]
        if base_factor not in names:
            raise ValueError(f"base_factor {base_factor!r} is not one of {names}")
        gb = abs(g[names.index(base_factor)])
        if gb == 0:
            raise ValueError(f"base_factor {base_factor!r} has a zero gradient component")
        u = sign * g / gb
    else:
        u = sign * g / np.linalg.norm(g)
    t = np.arange(int(n_steps), dtype=float)
    coded = x0[None, :] + t[:, None] * step * u[None, :]
    if clip:
        inside = np.all(np.abs(coded) <= 1 + 1e-12, axis=1)
        coded = coded[: max(1, int(np.argmin(inside)) if not inside.all() else len(coded))]
    ds = _path_dataset(coded, factors, f"steepest_{direction}_gradient", direction=direction, step=float(step),
                       base_factor=base_factor or "")
    ds["direction_coded"] = ("factor", u)
    ds["direction_coded"].attrs["description"] = "coded change per step divided by step"
    return ds


def design_table(design: xr.Dataset, units: str = "natural"):
    """A design as a wide pandas DataFrame (one column per factor, index ``run``, plus ``std_order``),
    ready to write as the CSV of runs to simulate (``units``: ``"natural"`` or ``"coded"``)."""
    import pandas as pd

    if units not in ("natural", "coded"):
        raise ValueError(f"units must be 'natural' or 'coded', got {units!r}")
    df = pd.DataFrame(design[units].values, columns=[str(f) for f in design.factor.values],
                      index=pd.Index(design.run.values, name="run"))
    df["std_order"] = design.std_order.values
    return df


def rows_as_set(coded, decimals: int = 8) -> list[tuple]:
    """Sorted list of rows (rounded), for comparing designs as multisets of runs regardless of order."""
    a = np.round(np.asarray(coded, dtype=float), decimals) + 0.0
    return sorted(map(tuple, a.tolist()))
