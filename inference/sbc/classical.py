"""The paper's classical procedure as an SBC method (issue #38, item 3e): Plackett-Burman screening of the nine
parameters -> steepest ascent -> Box-Behnken -> quadratic RSM -> solution set, the study machinery of
:func:`inference.virtual.classical.classical_procedure` unchanged, with the emulator as its DEM.

:class:`EmulatedRunner` stands in for :class:`inference.virtual.lab.DemRunner`: each design row's piles are
emulated piles at the row's three frictions (the emulator's parameters; the six other PB factors do not act on
an emulated pile, so the screening has to find the frictions as the real one must). The procedure calibrates one
response, the silhouette angle (the paper's photo angle), against the lab's mean; its budget is its own (15 PB +
at most 6 ascent + 17 BBD runs x ``replicates`` piles, + the verification piles), not the SBC's. It states no
posterior: its interval per parameter is that parameter's range over the RSM solution set (the iso-surface
inside the BBD box, :class:`surrogate.optimize.TargetSolution` ``ranges``), the same at every level; a
parameter the screening did not carry on has the PB centre and a zero-width interval.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from .coverage import MethodResult

__all__ = ["EmulatedRunner", "classical_method"]


@dataclass
class EmulatedRunner:
    """``run(stage, kind, design, replicates, plan=None)`` as :meth:`inference.virtual.lab.DemRunner.run`, the
    piles drawn from ``emulator`` (seeded ``rng``); ``piles`` counts them (shared with the copies the procedure
    makes with ``dataclasses.replace``: ``packing`` is accepted and means nothing here, every emulated pile is a
    draw of its own), ``wall_seconds`` per run is ``cpu_seconds_per_pile`` x its piles (the DEM cost the emulator
    stands for)."""

    emulator: object
    rng: np.random.Generator
    batch_size: int = 8
    cpu_seconds_per_pile: float = 0.0
    packing: str = "per_run"
    counter: list = field(default_factory=lambda: [0])

    @property
    def piles(self) -> int:
        return self.counter[0]

    def run(self, stage: str, kind: str, design, replicates: int, plan=None) -> xr.Dataset:
        em, r = self.emulator, int(replicates)
        missing = [n for n in em.names if n not in design.columns]
        if missing:
            raise ValueError(f"stage {stage}: the design lacks the emulated parameters {missing}")
        X = design[list(em.names)].to_numpy(float)
        n = len(X)
        Y = em.sample(np.repeat(X, r, axis=0), self.rng).reshape(n, r, len(em.observables))
        ds = xr.Dataset({q: (("run", "replicate"), Y[..., j]) for j, q in enumerate(em.observables)},
                        coords={"run": design["run"].to_numpy(), "replicate": np.arange(r)})
        for c in design.columns:
            if c != "run":
                ds[c] = ("run", design[c].to_numpy())
        ds["wall_seconds"] = ("run", np.full(n, self.cpu_seconds_per_pile * r))
        ds.attrs.update(stage=stage, stage_kind=kind, engine="emulator")
        self.counter[0] += n * r
        return ds


def classical_method(*, replicates: int = 2, verify_replicates: int = 3, cpu_seconds_per_pile: float = 0.0):
    """The classical procedure with ``replicates`` emulated piles per design run (see the module docstring)."""

    def method(emulator, lab, budget: int, seed: int, workdir: Path) -> MethodResult:
        from inference.virtual.classical import classical_procedure
        from inference.virtual.lab import ANGLE

        if ANGLE not in lab.observables:
            raise ValueError(f"the classical procedure calibrates {ANGLE}; the lab has {list(lab.observables)}")
        observed = float(np.asarray(lab.mean)[list(lab.observables).index(ANGLE)])
        runner = EmulatedRunner(emulator, np.random.default_rng(int(seed)),
                                cpu_seconds_per_pile=float(cpu_seconds_per_pile))
        res = classical_procedure(runner, observed, replicates=replicates, verify_replicates=verify_replicates,
                                  seed=int(seed) % (2**31), log=lambda *a, **k: None)
        est = np.array([res.estimate[n] for n in emulator.names], float)
        lo = np.array([res.solution.ranges.get(n, (e, e))[0] for n, e in zip(emulator.names, est)], float)
        hi = np.array([res.solution.ranges.get(n, (e, e))[1] for n, e in zip(emulator.names, est)], float)
        interval = {lv: (lo, hi) for lv in (0.5, 0.9, 0.94)}
        carried = [n for n in emulator.names if n in res.solution.ranges]
        return MethodResult(None, est, runner.piles, runner.piles * cpu_seconds_per_pile / 3600.0,
                            [(runner.piles, est)], interval=interval, hdi94=interval[0.94],
                            notes=f"classical: RSM solution-set ranges, not a posterior; carried on {carried}")

    return method
