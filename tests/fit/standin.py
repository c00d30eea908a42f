"""A cheap analytic stand-in for the lifted-cylinder DEM: the same parameter table, the same observables'
names, smooth known responses of the three frictions plus a pile's correlated packing noise (seeded by the
packing seed, as a DEM pile is).  Registered by :func:`register` as the scenario ``"analytic_pile"``, so it
runs through :func:`jaxdem.campaigns.run.run_campaign` and its resumable store exactly as the DEM does.

``$STANDIN_LOG``: a file that gets one line per pile simulated (to count simulations across a kill -9).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import xarray as xr

from jaxdem.scenarios import REGISTRY
from jaxdem.scenarios.base import Scenario
from jaxdem.scenarios.lifted_cylinder.parameters import PARAMETERS

NAME = "analytic_pile"
#: the noise of one pile: s.d. per observable and their correlation (angles share the packing)
NOISE_SD = {"repose_angle": 1.0, "repose_angle_silhouette": 1.1, "bulk_density": 2.0, "pile_height": 4e-4}
_CORR = np.array([[1.0, 0.8, -0.2, 0.6], [0.8, 1.0, -0.2, 0.5], [-0.2, -0.2, 1.0, 0.0], [0.6, 0.5, 0.0, 1.0]])


def responses(fpw, fpp, rf) -> dict:
    """The noise-free mean observables of the three frictions (arrays)."""
    a = 18 + 40 * (fpw - 0.28) + 22 * (fpp - 0.30) + 45 * (rf - 0.05) + 30 * (fpp - 0.45) * (rf - 0.11)
    return {"repose_angle": a,
            "repose_angle_silhouette": a + 0.8 + 10 * (fpw - 0.33),
            "bulk_density": 365 - 60 * (fpp - 0.30) - 25 * (fpw - 0.28) + 30 * (rf - 0.05),
            "pile_height": 0.012 + 0.004 * (fpp - 0.30) / 0.3 + 0.003 * (rf - 0.05) / 0.12}


@dataclass(frozen=True)
class StandinConfig:
    name: str = "standin"

    def as_dict(self) -> dict:
        return {"name": self.name}


def _config(preset, **changes):
    return preset if isinstance(preset, StandinConfig) else StandinConfig(name=str(preset or "standin"))


def simulate(params, *, preset, replicates, seed, dt, run_ids, progress, **options) -> xr.Dataset:
    p = REGISTRY[NAME].validate(params)
    n = len(p["friction_pp"])
    run_ids = np.arange(n) if run_ids is None else np.asarray(run_ids)
    mean = responses(p["friction_pw"], p["friction_pp"], p["rolling_friction_pp"])
    if os.environ.get("STANDIN_FAIL_ABOVE"):  # a pile that fails, as an unstable DEM pile or a LIGGGHTS timeout
        from jaxdem.scenarios.base import SimulationUnstable

        bad = np.flatnonzero(p["friction_pp"] > float(os.environ["STANDIN_FAIL_ABOVE"]))
        if len(bad):
            raise SimulationUnstable("stand-in failure above STANDIN_FAIL_ABOVE", run=int(bad[0]), step=0)
    names = list(NOISE_SD)
    L = np.array([NOISE_SD[q] for q in names])[:, None] * np.linalg.cholesky(_CORR)  # cov = diag(sd) C diag(sd)
    out = {q: np.zeros((n, replicates)) for q in names}
    seeds = np.zeros((n, replicates), np.int64)
    for i, r in enumerate(run_ids):
        for k in range(replicates):
            seeds[i, k] = int(seed) + 1000 * int(r) + k
            z = L @ np.random.default_rng(seeds[i, k]).standard_normal(len(names))
            for j, q in enumerate(names):
                out[q][i, k] = mean[q][i] + z[j]
            if os.environ.get("STANDIN_LOG"):
                with open(os.environ["STANDIN_LOG"], "a") as f:
                    f.write(f"{int(r)} {k}\n")
    ds = xr.Dataset({q: (("run", "replicate"), v, {"units": "1"}) for q, v in out.items()},
                    coords={"run": run_ids, "replicate": np.arange(replicates)})
    ds["packing_seed"] = (("run", "replicate"), seeds)
    ds["at_rest"] = (("run", "replicate"), np.ones((n, replicates), bool))
    ds["cpu_seconds"] = ("run", np.full(n, 1.0), {"units": "s"})
    for name in PARAMETERS:
        ds[name] = ("run", p[name])
    ds.attrs.update(source="tests/fit/standin.py (analytic stand-in)", preset="standin")
    if os.environ.get("STANDIN_SLEEP"):
        import time

        time.sleep(float(os.environ["STANDIN_SLEEP"]))
    return ds


SCENARIO = Scenario(name=NAME, parameters=PARAMETERS, config=_config, simulate=simulate, default_preset="standin",
                    description="analytic stand-in of the lifted cylinder (tests)")


def register() -> Scenario:
    REGISTRY[NAME] = SCENARIO
    return SCENARIO


def lab_piles(truth: dict, n: int = 6, seed: int = 12345) -> dict:
    """``n`` lab piles of the stand-in at ``truth`` (packing seeds of their own); the registry is left as it was
    (a test that registered nothing must not leave the stand-in to the next test in its process)."""
    had = REGISTRY.get(NAME)
    register()
    try:
        ds = simulate({k: np.array([v]) for k, v in truth.items()}, preset=StandinConfig(), replicates=n, seed=seed,
                      dt=None, run_ids=None, progress=False)
    finally:
        if had is None:
            del REGISTRY[NAME]
        else:
            REGISTRY[NAME] = had
    return {q: ds[q].values[0] for q in NOISE_SD}
