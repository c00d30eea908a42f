"""Worked example (issue #18): a new scenario is its functions and one registry entry.

A toy test, "drop": a few spheres dropped on a plate, the parameters are the seed-plate restitution and the
density; the response is the kinetic energy left after a short run.  It is registered from this file
(``monkeypatch.setitem`` on :data:`jaxdem.scenarios.REGISTRY`, so it is gone after the test), and run by
name through :func:`jaxdem.campaigns.run.run_campaign` into a resumable store, exactly as the lifted
cylinder is.  A real scenario would live in ``jaxdem/scenarios/<name>.py`` with one line in ``REGISTRY``.
"""
from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass

import numpy as np
import pytest
import xarray as xr

from jaxdem.campaigns.run import run_campaign
from jaxdem.scenarios import REGISTRY, get_scenario
from jaxdem.scenarios.base import Parameter, Phase, ProtocolBatch, Scenario, run_protocol

PARAMETERS = {p.name: p for p in [
    Parameter("restitution_pw", "e", "1", 0.5, 0.0, 1.0, True, False, "restitution sphere-plate"),
    Parameter("density", "rho", "kg m-3", 1000.0, 0.0, math.inf, True, True, "sphere density"),
]}


@dataclass(frozen=True)
class DropConfig:
    """Static configuration: ``n`` spheres of ``radius`` m dropped from ``height`` m, ``steps`` steps."""

    name: str = "toy"
    n: int = 3
    radius: float = 1e-3
    height: float = 3e-3
    steps: int = 60

    def as_dict(self) -> dict:
        return {"name": self.name, "n": self.n, "radius": self.radius, "height": self.height, "steps": self.steps}


def drop_config(preset, **changes) -> DropConfig:
    return preset if isinstance(preset, DropConfig) else DropConfig(name=preset, **changes)


def simulate_drop(params, *, preset, replicates, seed, dt, run_ids, progress, **options) -> xr.Dataset:
    """One batch: copy b = run * replicates + replicate, spheres dropped on a plate (jaxdem)."""
    from jaxdem.physics.shapes import sphere
    from jaxdem.physics.state import Bodies
    from jaxdem.physics.walls import make_walls
    from jaxdem.simulation import Params, Simulation

    cfg = preset
    p = get_scenario("drop").validate(params)
    n_runs = len(p["density"])
    run_ids = np.arange(n_runs) if run_ids is None else np.asarray(run_ids)
    copy_run = np.repeat(np.arange(n_runs), replicates)
    bodies = Bodies.from_templates(sphere(cfg.radius), n=cfg.n)
    walls = make_walls(planes=[dict(point=(0, 0, 0), normal=(0, 0, 1))])
    params_b = Params.create(density=p["density"][copy_run], youngs_modulus=1e6, poisson_ratio=0.3,
                             restitution_pp=0.5, friction_pp=0.3, rolling_friction_pp=0.0,
                             restitution_pw=p["restitution_pw"][copy_run], friction_pw=0.3, rolling_friction_pw=0.0,
                             walls=walls, gravity=(0, 0, -9.81))
    dt = 2e-6 if dt is None else dt
    sim = Simulation.create(bodies, dt=dt, domain=((-5e-3, -5e-3, -1e-3), (5e-3, 5e-3, 6e-3)), rolling_model="none")
    x = np.array([[3e-3 * (i - 1), 0.0, cfg.height] for i in range(cfg.n)])
    state = sim.init_state(params_b, x, batch=len(copy_run))
    batch = ProtocolBatch(sim=sim, state=state, params=params_b, dt=dt, chunk_steps=cfg.steps // 2, run_ids=run_ids,
                          copy_run=copy_run, ke_rest=np.zeros(len(copy_run)), label="drop")
    state, ke, ends = run_protocol(batch, (Phase("fall", cfg.steps * dt, 0.0, False),), progress)
    ds = xr.Dataset({"kinetic_energy": (("run", "replicate"), np.asarray(ke).reshape(n_runs, replicates),
                                        {"units": "J"}),
                     "lowest": (("run", "replicate"), np.asarray(state.pos)[..., 2].min(1).reshape(n_runs, replicates),
                                {"units": "m"})},
                    coords={"run": run_ids, "replicate": np.arange(replicates)})
    for name in PARAMETERS:
        ds[name] = ("run", p[name])
    ds.attrs.update(fall_end_time=ends["fall"], source="tests/repose/test_scenario_registry_example.py")
    return ds


DROP = Scenario(name="drop", parameters=PARAMETERS, config=drop_config, simulate=simulate_drop, default_preset="toy",
                description="spheres dropped on a plate (worked example)")


@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setitem(REGISTRY, "drop", DROP)  # the one registry line
    return DROP


def test_a_toy_scenario_runs_through_run_campaign_by_name(registered, tmp_path):
    design = {"restitution_pw": [0.3, 0.9], "density": [900.0, 1100.0]}
    store = tmp_path / "drop.nc"
    ds = run_campaign("drop", design, store, replicates=2, batch_size=1, quiet=True)
    assert ds.sizes == {"run": 2, "replicate": 2}
    assert np.all(np.isfinite(ds["kinetic_energy"].values)) and np.all(ds["kinetic_energy"].values > 0)
    np.testing.assert_allclose(ds["density"].values, [900.0, 1100.0])
    # the spheres fell: still above the plate, below where they started
    assert np.all(ds["lowest"].values < DropConfig().height) and np.all(ds["lowest"].values > 0)
    # the store is resumable: the same call simulates nothing and returns the same runs
    again = run_campaign("drop", design, store, replicates=2, batch_size=1, quiet=True)
    np.testing.assert_array_equal(again["kinetic_energy"].values, ds["kinetic_energy"].values)
    assert '"replicates": 2' in again.attrs["campaign_config"]


def test_unknown_scenario_and_engine_are_clear_errors(registered, tmp_path):
    with pytest.raises(ValueError, match=r"unknown scenario 'dorp': known \[.*'drop'.*'lifted_cylinder'"):
        run_campaign("dorp", {"density": [1000.0]}, tmp_path / "x.nc")
    with pytest.raises(ValueError, match=r"unknown engine 'lammps': known \['jaxdem', 'liggghts'\]"):
        run_campaign("drop", {"density": [1000.0]}, tmp_path / "x.nc", engine="lammps")
    # the LIGGGHTS engine runs only scenarios with a LIGGGHTS twin (refused before anything runs)
    with pytest.raises(ValueError, match=r"scenario 'drop' has no LIGGGHTS twin: engine 'liggghts' runs "
                                         r"\['lifted_cylinder'\]"):
        run_campaign("drop", {"density": [1000.0]}, tmp_path / "x.nc", engine="liggghts")
    assert not (tmp_path / "x.nc").exists()


def test_cli_looks_the_scenario_up_in_the_registry(capsys):
    from inference.cli import main

    assert main(["simulate", "--scenario", "nope", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--scenario 'nope' is not known; known: lifted_cylinder" in err[0], err


def _drop_time_step(cfg, params) -> float:
    """A toy critical step: heavier spheres get a longer step, so the lightest set is the most critical."""
    return float(2e-6 * np.sqrt(np.min(params["density"]) / 1000.0))


def test_time_step_design_keeps_one_time_step_while_a_store_grows(monkeypatch, tmp_path):
    """A store grown a few runs at a time (the steepest ascent) resumes when the whole plan sets its time step;
    without the plan, a later run that changes the critical step makes the store refuse to resume."""
    from jaxdem.campaigns.store import StoreMismatch

    monkeypatch.setitem(REGISTRY, "drop", dataclasses.replace(DROP, time_step=_drop_time_step))
    plan = {"restitution_pw": [0.5, 0.5, 0.5], "density": [1100.0, 1000.0, 800.0]}
    first = {k: v[:1] for k, v in plan.items()}
    store = tmp_path / "grown.nc"
    a = run_campaign("drop", first, store, batch_size=1, quiet=True, time_step_design=plan)
    b = run_campaign("drop", plan, store, batch_size=1, quiet=True, time_step_design=plan)
    assert b.sizes["run"] == 3
    np.testing.assert_array_equal(b["kinetic_energy"].values[:1], a["kinetic_energy"].values)
    dt = json.loads(b.attrs["campaign_config"])["dt"]
    assert dt == pytest.approx(_drop_time_step(None, {"density": np.array(plan["density"])}))
    # the old behaviour: the first call's dt comes from its own runs only, and the grown design asks for another
    other = tmp_path / "no_plan.nc"
    run_campaign("drop", first, other, batch_size=1, quiet=True)
    with pytest.raises(StoreMismatch, match="dt"):
        run_campaign("drop", plan, other, batch_size=1, quiet=True)
