"""The paper's classical procedure as an SBC method (:mod:`inference.sbc.classical`): on an emulator where the three
frictions act, the procedure's own machinery runs with the emulator as its DEM, counts its piles, carries the
frictions on past the screening and states its solution-set ranges as intervals (no ranks: no posterior)."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from inference.sbc import fit_emulator, run_sbc
from inference.sbc.classical import EmulatedRunner, classical_method

NAMES = ["friction_pw", "friction_pp", "rolling_friction_pp"]
LO, HI = np.array([0.28, 0.30, 0.05]), np.array([0.38, 0.60, 0.17])
OBS = ("repose_angle_silhouette", "bulk_density")


@pytest.fixture(scope="module")
def emulator():
    rng = np.random.default_rng(5)
    X = LO + (HI - LO) * rng.random((200, 3))
    z = 2 * (X - LO) / (HI - LO) - 1
    mean = np.column_stack([27 + 2.0 * z[:, 0] + 1.5 * z[:, 1] + 4.0 * z[:, 2] - 0.5 * z[:, 2] ** 2,
                            330 - 15 * z[:, 1] - 3 * z[:, 2]])
    Y = mean + rng.standard_normal((200, 2)) * np.array([0.5, 1.5])
    return fit_emulator(X, Y, NAMES, LO, HI, OBS, source="synthetic")


def test_the_runner_emulates_each_design_row_and_counts_the_piles(emulator):
    runner = EmulatedRunner(emulator, np.random.default_rng(0), cpu_seconds_per_pile=100.0)
    design = pd.DataFrame({"run": [3, 7], "friction_pw": [0.3, 0.36], "friction_pp": [0.4, 0.5],
                           "rolling_friction_pp": [0.06, 0.16], "restitution_pp": [0.1, 0.2]})
    ds = runner.run("pb", "pb", design, 3)
    assert ds["repose_angle_silhouette"].shape == (2, 3) and ds["run"].values.tolist() == [3, 7]
    assert float(ds["repose_angle_silhouette"][1].mean()) > float(ds["repose_angle_silhouette"][0].mean()) + 3
    assert runner.piles == 6 and float(ds["wall_seconds"].sum()) == pytest.approx(600.0)
    with pytest.raises(ValueError, match="lacks the emulated parameters"):
        runner.run("pb", "pb", design.drop(columns="friction_pp"), 1)


def test_the_classical_procedure_runs_as_an_sbc_method(emulator, tmp_path):
    ds = run_sbc(classical_method(replicates=2, cpu_seconds_per_pile=60.0), emulator, tmp_path, n_truths=2, n_lab=6,
                 budget=60, progress=False)
    piles = ds["piles"].values
    # PB 15 runs, >= 1 ascent step, a BBD of >= 3 factors (17 runs; more when the screening carries more on), 3 to
    # verify; 2 piles a run
    assert np.all(piles >= 2 * (15 + 1 + 17) + 3)
    assert np.all(ds["rank"].values == -1)  # no posterior, no rank
    assert np.all(np.isfinite(ds["error"].values)) and np.all(ds["error"].values <= 1.0)
    assert float(ds["cpu_hours"][0]) == pytest.approx(int(piles[0]) * 60.0 / 3600)
