"""Priors over the contact parameters (natural units), independent per parameter.

Default: uniform over the design box (where the surrogate is valid).  Informative: a normal
``N(mu, sd)`` truncated to the box, e.g. from the inclined-plane friction measurements.  The box
always bounds the support: outside it the surrogate extrapolates and the prior density is zero.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = ["Uniform", "TruncatedNormal", "Prior", "make_prior", "parse_prior_spec"]


@dataclass(frozen=True)
class Uniform:
    low: float
    high: float

    def logpdf(self, x):
        x = np.asarray(x, float)
        inside = (x >= self.low) & (x <= self.high)
        return np.where(inside, -np.log(self.high - self.low), -np.inf)

    def sample(self, rng, n):
        return rng.uniform(self.low, self.high, n)

    def mean_var(self):
        return 0.5 * (self.low + self.high), (self.high - self.low) ** 2 / 12.0

    def describe(self):
        return f"uniform({self.low:g}, {self.high:g})"


@dataclass(frozen=True)
class TruncatedNormal:
    mu: float
    sd: float
    low: float
    high: float

    def __post_init__(self):
        if not (np.isfinite(self.mu) and np.isfinite(self.sd)) or self.sd <= 0:
            raise ValueError(f"normal prior needs finite mu and sd > 0, got mu={self.mu}, sd={self.sd}")

    @property
    def _dist(self):
        a, b = (self.low - self.mu) / self.sd, (self.high - self.mu) / self.sd
        return stats.truncnorm(a, b, loc=self.mu, scale=self.sd)

    def logpdf(self, x):
        x = np.asarray(x, float)
        inside = (x >= self.low) & (x <= self.high)
        with np.errstate(divide="ignore"):
            return np.where(inside, self._dist.logpdf(np.clip(x, self.low, self.high)), -np.inf)

    def sample(self, rng, n):
        return self._dist.rvs(size=n, random_state=rng)

    def mean_var(self):
        d = self._dist
        return float(d.mean()), float(d.var())

    def describe(self):
        return f"normal({self.mu:g}, {self.sd:g}) truncated to [{self.low:g}, {self.high:g}]"


class Prior:
    """Independent prior over named parameters (natural units)."""

    def __init__(self, names, marginals):
        self.names = tuple(names)
        self.marginals = list(marginals)
        if len(self.names) != len(self.marginals):
            raise ValueError("one marginal prior per parameter is needed")
        self.lower = np.array([m.low for m in self.marginals], float)
        self.upper = np.array([m.high for m in self.marginals], float)

    def logpdf(self, x):
        x = np.atleast_2d(np.asarray(x, float))
        out = np.zeros(len(x))
        for j, m in enumerate(self.marginals):
            out = out + m.logpdf(x[:, j])
        return out

    def sample(self, rng, n):
        return np.column_stack([m.sample(rng, n) for m in self.marginals])

    def mean_var(self):
        mv = np.array([m.mean_var() for m in self.marginals])
        return mv[:, 0], mv[:, 1]

    def describe(self) -> dict:
        return {n: m.describe() for n, m in zip(self.names, self.marginals)}

    @property
    def informative(self) -> bool:
        return any(isinstance(m, TruncatedNormal) for m in self.marginals)


def make_prior(names, lower, upper, normals: dict | None = None) -> Prior:
    """Uniform over ``[lower, upper]`` per parameter, except ``normals = {name: (mu, sd)}``, which get a
    normal truncated to the box.  Unknown names raise ValueError."""
    names = tuple(names)
    normals = dict(normals or {})
    unknown = sorted(set(normals) - set(names))
    if unknown:
        raise ValueError(f"prior given for unknown parameter(s) {unknown}; parameters are {list(names)}")
    margs = []
    for n, lo, hi in zip(names, lower, upper):
        lo, hi = float(lo), float(hi)
        if not lo < hi:
            raise ValueError(f"parameter {n!r}: low {lo} must be below high {hi}")
        if n in normals:
            mu, sd = normals[n]
            margs.append(TruncatedNormal(float(mu), float(sd), lo, hi))
        else:
            margs.append(Uniform(lo, hi))
    return Prior(names, margs)


def parse_prior_spec(spec: str) -> tuple[str, tuple[float, float]]:
    """``"NAME=normal:MU:SD"`` -> ``(NAME, (MU, SD))``."""
    try:
        name, rhs = spec.split("=", 1)
        kind, mu, sd = rhs.split(":")
        mu, sd = float(mu), float(sd)
    except ValueError:
        raise ValueError(f"bad prior {spec!r}: expected NAME=normal:MU:SD, "
                         "e.g. friction_pw=normal:0.326:0.03") from None
    if kind.strip().lower() != "normal":
        raise ValueError(f"bad prior {spec!r}: only 'normal' priors are supported "
                         "(uniform over the box is the default)")
    if not (np.isfinite(mu) and np.isfinite(sd)) or sd <= 0:
        raise ValueError(f"bad prior {spec!r}: SD must be > 0 and MU finite")
    return name.strip(), (mu, sd)
