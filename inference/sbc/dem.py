"""The DEM itself in place of the emulator (issue #38, item 4): SBC's methods on real piles, to check the
emulator's verdicts at a few truths.

A method reads of its "emulator" only the box (``names``, ``lower``, ``upper``) and the ``observables``
(:class:`DemBox`); the piles come from :class:`CampaignPiles`, one resumable campaign store
(:class:`inference.fit.simulator.CampaignSimulator`): a method that asks again for a run id already simulated
(a resumed calibration, seeded, asks for the same points) reads it back, so a killed check simulates every pile
once.  ``demcal fit`` needs none of this: it has the DEM in its loop already.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = ["DemBox", "CampaignPiles"]


@dataclass(frozen=True)
class DemBox:
    """The calibrated box and the observables: what an SBC method reads of an emulator besides its piles."""

    names: tuple
    lower: np.ndarray
    upper: np.ndarray
    observables: tuple


class CampaignPiles:
    """``piles(X, run_ids) -> (n, len(observables))`` from a :class:`~inference.fit.simulator.CampaignSimulator`
    (one pile per run); the runs asked for so far form the campaign's plan.  ``cpu_hours``: the store's CPU."""

    def __init__(self, simulator, observables):
        self.simulator, self.observables = simulator, tuple(observables)
        self.names = [f.name for f in simulator.factors]
        self.plan = pd.DataFrame({"run": np.array([], int), **{n: np.array([], float) for n in self.names}})
        self.runs = None

    def piles(self, X, run_ids) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, float))
        ids = np.asarray(run_ids, int)
        if len(ids) != len(X) or len(set(ids.tolist())) != len(ids):
            raise ValueError(f"run ids {ids.tolist()} must be unique, one per point ({len(X)})")
        new = pd.DataFrame({"run": ids, **{n: X[:, k] for k, n in enumerate(self.names)}})
        self.plan = pd.concat([self.plan[~self.plan.run.isin(ids)], new], ignore_index=True)
        self.runs = self.simulator(self.plan, new_points=len(X))
        sel = self.runs.sel(run=ids.tolist())
        return np.column_stack([np.asarray(sel[q].values, float).reshape(len(ids), -1).mean(1)
                                for q in self.observables])

    @property
    def cpu_hours(self) -> float:
        if self.runs is None or "cpu_seconds" not in self.runs:
            return 0.0
        v = np.asarray(self.runs["cpu_seconds"].values, float)
        return float(np.nansum(v) / 3600.0)
