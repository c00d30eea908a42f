"""One batch of the lifted-cylinder test with jaxdem: build, run the phases, measure, return the Dataset."""
from __future__ import annotations

import time

import numpy as np

from ..base import run_protocol
from .build import build_scenario, fill_of, phase_protocol
from .config import ReposeConfig, resolve_config
from .dataset import measure_piles, repose_dataset

__all__ = ["simulate_repose"]


def simulate_repose(
    params: dict | None = None,
    *,
    preset: str | ReposeConfig = "tiny",
    replicates: int = 1,
    seed: int = 0,
    dt: float | None = None,
    run_ids=None,
    progress=True,
    measure_image: bool = True,
    return_state: bool = False,
    packing: str = "shared",
    store_positions: bool = True,
    **config_changes,
):
    """Run the lifted-cylinder test for a batch of parameter sets and replicates; return a Dataset.

    ``params``: name -> scalar or (n_runs,) array (missing names take :data:`DEFAULTS`); ``preset`` a
    preset name or :class:`~jaxdem.scenarios.lifted_cylinder.config.ReposeConfig` (``config_changes`` override
    its fields, e.g. ``rolling_model="cdt"``); ``replicates`` random packings per parameter set; ``packing="shared"``:
    replicate r uses seed ``seed + r`` for every run (common random numbers: differences between runs
    are parameter effects plus chaos, identical runs give identical piles); ``packing="per_run"``: every
    run and replicate has its own packing, seed ``seed + 1000 * run_id + r`` (independent replicates, as
    a design's centre points need; the same seeds whatever the batching); ``dt`` (s) fixes the time step
    (default: ``dt_fraction`` of the Rayleigh step for the most critical run of this batch; fix it to
    reuse the compiled program across batches).
    ``progress``: True for a tqdm bar of simulated time, a callable for status text, False for quiet.

    Three steps: :func:`build_scenario` (packings, walls, parameters, compiled simulation),
    :func:`~jaxdem.scenarios.base.run_protocol` of :func:`phase_protocol` (settle, lift, rest) and the
    measurement of the piles.

    Returns an ``xarray.Dataset`` with dims ``run`` and ``replicate``: the parameters (per run), the
    repose angle (geometric: ``repose_angle``, ``_left``, ``_right``, ``_spread``, ``_fit_r2``; image:
    ``repose_angle_image``, ...), ``pile_height``, ``pile_base_radius``, ``final_kinetic_energy``,
    ``seeds_on_plate``, ``at_rest``, the settled fill (``fill_height``, ``fill_level``, ``seed_mass``,
    ``bulk_density``), the discharge (``discharge_fraction`` over ``lift_height``, ``outside_fraction``,
    ``outside_fraction_lift_end``, ``final_lift_height``, ``discharge_height_50``, ``_90``),
    ``simulated_time``, ``wall_seconds``, ``cpu_seconds``, ``packing_seed``, and provenance attrs (among them
    ``rolling_model`` and ``limit_normal_force``); every variable with ``units`` (docs/repose.md, "Result Dataset");
    with ``store_positions`` also the final sub-sphere
    centres ``final_sphere_position`` (run, replicate, sphere, xyz; m, float32) and ``sphere_radius`` (m),
    so the piles can be measured again (:func:`remeasure_repose`).
    Raises :class:`jaxdem.scenarios.base.SimulationUnstable` naming the run and step on NaN, seeds leaving
    the domain or an energy blow-up.
    """
    t_wall0, t_cpu0 = time.perf_counter(), time.process_time()
    cfg = resolve_config(preset, **config_changes)
    scn = build_scenario(cfg, params, replicates=replicates, seed=seed, dt=dt, run_ids=run_ids, packing=packing)
    state, ke, ends = run_protocol(scn, phase_protocol(cfg), progress)
    fill = scn.fill if scn.fill is not None else fill_of(scn, state)
    xs = scn.sim.sphere_positions(state)
    res = measure_piles(xs, np.asarray(scn.bodies.sphere_radius), cfg, scn.n_runs, scn.replicates, measure_image)
    fill_flat = {k: np.asarray(v).reshape(-1) for k, v in fill.items()}
    ds = repose_dataset(scn, state, ke, ends, fill_flat, res, time.perf_counter() - t_wall0, store_positions, packing,
                        cpu=time.process_time() - t_cpu0)
    if return_state:
        return ds, (scn.sim, state, scn.params)
    return ds
