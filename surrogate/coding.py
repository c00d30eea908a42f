"""Coded <-> natural units for experimental-design factors.

Convention (Design-Expert / R ``rsm``): a factor with natural levels ``low`` and
``high`` has coded value ``x = (v - centre) / half_range`` with
``centre = (low + high) / 2`` and ``half_range = (high - low) / 2``, so ``low`` is
coded -1 and ``high`` is coded +1.  Natural values keep the factor's own units
(e.g. Young's modulus in MPa as printed in Tao et al. 2023).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

__all__ = ["Factor", "parse_factor", "code", "decode", "to_coded", "to_natural", "factor_names"]


def code(natural, lower, upper) -> np.ndarray:
    """Natural -> coded units over a box: ``lower`` -> -1, ``upper`` -> +1, the centre -> 0.

    The one implementation of the transform (:func:`to_coded`, :meth:`Factor.to_coded`,
    :mod:`surrogate.gp` and the calibration's surrogates use it).

    Parameters
    ----------
    natural : array_like
        Natural values, shape ``(..., k)`` (or anything broadcasting against ``lower``).
    lower, upper : array_like
        Natural values at coded -1 and +1, shape ``(k,)`` (or scalars).

    Returns
    -------
    numpy.ndarray
        ``(natural - (lower + upper) / 2) / ((upper - lower) / 2)``.
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    return (np.asarray(natural, float) - 0.5 * (lower + upper)) / (0.5 * (upper - lower))


def decode(coded, lower, upper) -> np.ndarray:
    """Coded -> natural units over a box (the inverse of :func:`code`).

    Parameters
    ----------
    coded : array_like
        Coded values, shape ``(..., k)``.
    lower, upper : array_like
        Natural values at coded -1 and +1, shape ``(k,)`` (or scalars).

    Returns
    -------
    numpy.ndarray
        ``(lower + upper) / 2 + coded * (upper - lower) / 2``.
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    return 0.5 * (lower + upper) + np.asarray(coded, float) * 0.5 * (upper - lower)


@dataclass(frozen=True)
class Factor:
    """One design factor: ``name`` and the natural values ``low``/``high`` at coded -1/+1."""

    name: str
    low: float
    high: float
    units: str = "-"

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"factor name must be a non-empty string, got {self.name!r}")
        lo, hi = float(self.low), float(self.high)
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise ValueError(f"factor {self.name!r}: LOW and HIGH must be finite numbers, "
                             f"got {self.low!r}, {self.high!r}")
        if not lo < hi:
            raise ValueError(f"factor {self.name!r}: LOW must be < HIGH, got LOW={lo:g} >= HIGH={hi:g}")
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)

    @property
    def centre(self) -> float:
        return 0.5 * (self.low + self.high)

    @property
    def half_range(self) -> float:
        return 0.5 * (self.high - self.low)

    def to_coded(self, natural):
        """Natural value(s) -> coded value(s)."""
        return code(natural, self.low, self.high)

    def to_natural(self, coded):
        """Coded value(s) -> natural value(s)."""
        return decode(coded, self.low, self.high)


def parse_factor(spec: str, units: str = "-") -> Factor:
    """Parse ``"NAME:LOW:HIGH"`` (the CLI's ``--factor`` syntax) into a :class:`Factor`."""
    parts = str(spec).rsplit(":", 2)
    if len(parts) != 3 or not parts[0]:
        raise ValueError(f"bad factor spec {spec!r}: expected NAME:LOW:HIGH, e.g. friction_pp:0.36:0.48")
    name, lo, hi = parts
    try:
        lo_f, hi_f = float(lo), float(hi)
    except ValueError:
        raise ValueError(f"bad factor spec {spec!r}: LOW and HIGH must be numbers") from None
    return Factor(name, lo_f, hi_f, units)


def _as_factors(factors: Iterable[Factor]) -> list[Factor]:
    out = list(factors)
    if not out:
        raise ValueError("at least one factor is required")
    for f in out:
        if not isinstance(f, Factor):
            raise TypeError(f"expected Factor, got {type(f).__name__}")
    names = [f.name for f in out]
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate factor names in {names}")
    return out


def factor_names(factors: Sequence[Factor]) -> list[str]:
    return [f.name for f in factors]


def _box(values, factors: Sequence[Factor]):
    """``(x, lows, highs)`` for an array ``(..., k)`` whose last axis holds the factors."""
    fs = _as_factors(factors)
    x = np.asarray(values, dtype=float)
    if x.shape[-1] != len(fs):
        raise ValueError(f"last axis has {x.shape[-1]} columns but {len(fs)} factors were given")
    return x, np.array([f.low for f in fs]), np.array([f.high for f in fs])


def to_coded(natural, factors: Sequence[Factor]) -> np.ndarray:
    """Array ``(..., k)`` of natural values -> coded values (last axis = factors, in order)."""
    return code(*_box(natural, factors))


def to_natural(coded, factors: Sequence[Factor]) -> np.ndarray:
    """Array ``(..., k)`` of coded values -> natural values."""
    return decode(*_box(coded, factors))
