"""The DEM in the loop: a calibration's piles through one resumable campaign store.

:class:`CampaignSimulator` is called with the calibration's whole plan so far (a DataFrame: ``run`` and the
calibrated factors) and returns the runs Dataset of that plan: :func:`jaxdem.campaigns.run.run_campaign`
simulates the runs the store lacks and reads the others back, so a killed calibration rerun with the same
command simulates every pile once.  Every run is one pile (one replicate) with its own packing
(``packing="per_run"``, seed ``packing_seed + 1000 run``); the default seed block keeps the calibration's
packings apart from those of a lab made with small seeds (``demcal simulate --seed 0``).  The time step is
that of the whole box (its corners), so every call asks for the same one and the store always resumes.
"""
from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

__all__ = ["CampaignSimulator", "PACKING_SEED_BASE", "FAILED_RUNS"]

#: beside the store: ``{run id: reason}`` of the piles that failed (each tried once)
FAILED_RUNS = "failed_runs.json"

#: the calibration's packing seeds start here (+ 1_000_000 x --seed): apart from a lab's seeds 0, 1, ...
PACKING_SEED_BASE = 50_000_000


def _one_pile_per_program(preset, config: dict) -> bool:
    from jaxdem.scenarios.lifted_cylinder.config import resolve_config
    from jaxdem.scenarios.lifted_cylinder.run import AUTO_GROUPS_MIN_SEEDS

    return resolve_config(preset or "medium", **config).n_seeds >= AUTO_GROUPS_MIN_SEEDS


@dataclass
class CampaignSimulator:
    """``simulator(plan) -> runs Dataset`` (see the module docstring).

    ``fixed``: every other parameter's value (SI); ``config``: preset field changes; ``options``: scenario
    options (``measure_image``, ``store_positions``); ``client``/``workers``: Dask (a batch of points is cut
    into ``workers`` tasks); ``engine_options``: e.g. ``{"liggghts": PATH}``."""

    store: Path
    factors: list
    fixed: dict = field(default_factory=dict)
    scenario: str = "lifted_cylinder"
    preset: object = None
    engine: str = "jaxdem"
    config: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    seed: int = 0
    client: object = None
    workers: int = 1
    engine_options: dict = field(default_factory=dict)
    quiet: bool = True

    @property
    def packing_seed(self) -> int:
        return PACKING_SEED_BASE + 1_000_000 * int(self.seed)

    def campaign_batch(self, points: int) -> int:
        """Runs per campaign batch: one pile where a pile is its own program anyway (a CPU and >= 1000 seeds,
        :data:`~jaxdem.scenarios.lifted_cylinder.run.AUTO_GROUPS_MIN_SEEDS`): every pile is stored as it finishes
        and Dask spreads single piles over the workers; else the batch's points shared out over the workers
        (one vmapped program each)."""
        if self.scenario == "lifted_cylinder" and _one_pile_per_program(self.preset, self.config):
            return 1
        return max(1, -(-int(points) // max(1, int(self.workers)))) if self.client is not None else max(1, points)

    def box_corners(self) -> pd.DataFrame:
        """Every corner of the calibrated box, the other parameters fixed (the time step's design)."""
        names = [f.name for f in self.factors]
        corners = np.array(list(itertools.product(*[(f.low, f.high) for f in self.factors])), float)
        df = pd.DataFrame(corners, columns=names)
        for k, v in self.fixed.items():
            if k not in names:
                df[k] = float(v)
        return df

    def design(self, plan: pd.DataFrame) -> pd.DataFrame:
        """The campaign design of ``plan``: run ids and the calibrated factors, the fixed values beside them."""
        names = [f.name for f in self.factors]
        df = plan[["run", *names]].copy()
        for k, v in self.fixed.items():
            if k not in names:
                df[k] = float(v)
        return df

    @property
    def failed_path(self) -> Path:
        """``failed_runs.json`` beside the store: the runs whose pile failed, each tried once."""
        return Path(self.store).with_name(FAILED_RUNS)

    def failed_runs(self) -> dict:
        """``{run id: reason}`` of the piles that failed (went unstable, or LIGGGHTS past its time limit)."""
        p = self.failed_path
        return {int(k): v for k, v in json.loads(p.read_text()).items()} if p.exists() else {}

    def __call__(self, plan: pd.DataFrame, new_points: int | None = None) -> xr.Dataset:
        """The runs of ``plan``; the missing ones (``new_points`` of them: the batch's size) are simulated in
        :meth:`campaign_batch` runs per campaign batch (each one stored as it finishes).  A pile that fails
        (:class:`~jaxdem.scenarios.base.SimulationUnstable`: unstable, or a LIGGGHTS pile past its time limit) is
        recorded in :attr:`failed_path` and not tried again; the Dataset lacks it (the fit reads it as unmeasured)."""
        from jaxdem.campaigns.run import run_campaign
        from jaxdem.campaigns.store import read_netcdf
        from jaxdem.scenarios.base import SimulationUnstable

        from .loop import _write_text

        failed = self.failed_runs()
        todo = plan[~plan["run"].isin(list(failed))]
        batch = self.campaign_batch(int(new_points or len(plan)))
        eng = {} if self.engine == "jaxdem" else {"engine": self.engine, "engine_options": dict(self.engine_options)}

        def campaign(size):
            return run_campaign(self.scenario, self.design(todo), self.store, preset=self.preset, replicates=1,
                                seed=self.packing_seed, batch_size=min(size, 64), quiet=self.quiet,
                                options={"packing": "per_run", **self.options}, client=self.client,
                                time_step_design=self.box_corners(), **eng, **self.config).load()

        try:
            return campaign(batch)
        except SimulationUnstable as exc:  # the other batches are stored
            reason = str(exc).splitlines()[0]
        if batch > 1:  # the failed batches again, one pile each: only the piles that fail are recorded
            try:
                return campaign(1)
            except SimulationUnstable as exc:
                reason = str(exc).splitlines()[0]
        ds = read_netcdf(self.store).load() if Path(self.store).exists() else None
        have = set() if ds is None else set(np.asarray(ds["run"].values).tolist())
        failed.update({int(r): reason for r in todo["run"] if int(r) not in have})
        _write_text(self.failed_path, json.dumps({str(k): v for k, v in sorted(failed.items())}, indent=1))
        if ds is None:
            raise RuntimeError(f"no pile of the plan could be simulated ({reason}); the failed runs are listed in "
                               f"{self.failed_path}")
        return ds.sel(run=[r for r in todo["run"].tolist() if r in have])
