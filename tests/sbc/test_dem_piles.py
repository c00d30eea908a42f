"""The DEM in place of the emulator (issue #38, item 4): SBC's GrainLearning method drives a campaign store
through :class:`inference.sbc.dem.CampaignPiles`; a rerun reads every pile back; a changed point is refused."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from inference.sbc.dem import CampaignPiles, DemBox

NAMES = ("friction_pp", "rolling_friction_pp")


class _FakeCampaign:
    """A campaign store in memory: each run id simulated once, its point checked on every later call."""

    def __init__(self, nan_above: float = np.inf):
        from surrogate.coding import Factor

        self.nan_above = nan_above  # friction_pp above it: a pile too flat to measure (NaN angle)
        self.factors = [Factor("friction_pp", 0.3, 0.6), Factor("rolling_friction_pp", 0.05, 0.17)]
        self.stored, self.simulated = {}, []

    def __call__(self, plan: pd.DataFrame, new_points=None) -> xr.Dataset:
        for r in plan.itertuples():
            x = (r.friction_pp, r.rolling_friction_pp)
            if r.run in self.stored and self.stored[r.run] != x:
                raise ValueError(f"run {r.run} changed")
            if r.run not in self.stored:
                self.stored[r.run] = x
                self.simulated.append(r.run)
        runs = sorted(self.stored)
        X = np.array([self.stored[r] for r in runs])
        angle = np.where(X[:, :1] > self.nan_above, np.nan, 20 + 30 * X[:, :1] + 40 * X[:, 1:])
        return xr.Dataset({"repose_angle": (("run", "replicate"), angle),
                           "bulk_density": (("run", "replicate"), (400 - 90 * X[:, :1])),
                           "cpu_seconds": (("run", "replicate"), np.full((len(runs), 1), 90.0))},
                          coords={"run": runs, "replicate": [0]})


def test_campaign_piles_keep_the_plan_and_read_finished_runs_back():
    sim = _FakeCampaign()
    piles = CampaignPiles(sim, ["repose_angle"])
    a = piles.piles([[0.4, 0.1], [0.5, 0.1]], [0, 1])
    b = piles.piles([[0.6, 0.17]], [2])
    np.testing.assert_allclose(a[:, 0], [20 + 12 + 4, 20 + 15 + 4])
    np.testing.assert_allclose(b[:, 0], [20 + 18 + 6.8])
    again = CampaignPiles(sim, ["repose_angle"]).piles([[0.4, 0.1], [0.5, 0.1]], [0, 1])  # a resumed method
    np.testing.assert_array_equal(again, a)
    assert sim.simulated == [0, 1, 2] and piles.cpu_hours == pytest.approx(3 * 90 / 3600)
    with pytest.raises(ValueError, match="unique"):
        piles.piles([[0.4, 0.1], [0.5, 0.1]], [3, 3])


def test_grainlearning_drives_the_campaign_and_a_rerun_simulates_nothing(tmp_path):
    pytest.importorskip("grainlearning", reason="GrainLearning not installed (pip install --no-deps "
                                                "grainlearning==2.0.5)")
    from inference.fit import lab_from_values
    from inference.sbc.methods import grainlearning_method

    obs = ("repose_angle", "bulk_density")  # GrainLearning scales its errors by the range over the observables
    box = DemBox(NAMES, np.array([0.3, 0.05]), np.array([0.6, 0.17]), obs)
    lab = lab_from_values({"repose_angle": np.array([36.0, 36.5, 35.5]), "bulk_density": np.array([359, 360, 361.0])},
                          "toy lab", "csv")
    sim = _FakeCampaign(nan_above=0.5)  # some piles unmeasured: no weight, counted, never a NaN in the filter
    method = grainlearning_method(num_samples=6, num_iter=2,
                                  simulator=lambda seed: CampaignPiles(sim, obs))
    first = method(box, lab, 12, 3, tmp_path / "a")
    n = len(sim.simulated)
    second = method(box, lab, 12, 3, tmp_path / "b")
    assert first.piles == 12 and n == 12 and len(sim.simulated) == n  # the rerun asked for the same points
    np.testing.assert_array_equal(first.draws, second.draws)
    assert first.cpu_hours == pytest.approx(12 * 90 / 3600)
    n_nan = sum(x[0] > 0.5 for x in sim.stored.values())
    assert n_nan > 0 and f"{n_nan} pile(s) with an unmeasured observable" in first.notes
    assert np.all(np.isfinite(first.draws)) and np.all(first.draws[:, 0] <= 0.5 + 1e-9)
