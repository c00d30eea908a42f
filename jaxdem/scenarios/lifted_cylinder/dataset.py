"""The lifted-cylinder output: the piles measured (geometric, image, silhouette angles; :mod:`jaxdem.measure.pile`)
and the batch's Dataset (dims ``run``, ``replicate``; parameters, angles, pile state, final piles, provenance)."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import xarray as xr

from ...measure.pile import PILE_ANGLE_NAMES, pile_angles
from ..base import versions
from .build import LiftedCylinderBatch, phase_protocol
from .config import ReposeConfig
from .parameters import PARAMETERS

__all__ = ["measure_piles", "remeasure_repose", "repose_dataset"]


def measure_piles(xs, rad, cfg: ReposeConfig, n_runs: int, R: int, measure_image: bool = True) -> dict:
    """Geometric, image and silhouette repose angles (:func:`jaxdem.measure.pile.pile_angles`) of the final
    piles ``xs`` (B, S, 3), ``rad`` (B, S) (m); copy b = run * R + replicate.  Returns name -> (n_runs, R)
    arrays (NaN where a pile is too flat)."""
    res = {k: np.full((n_runs, R), np.nan) for k in PILE_ANGLE_NAMES}
    for b in range(n_runs * R):
        i, r = divmod(b, R)
        one = pile_angles(xs[b], rad[b], center=(0.0, 0.0), plate_radius=cfg.plate_extent, n_slices=cfg.n_slices,
                          slice_width=cfg.slice_width, n_views=cfg.n_views, measure_image=measure_image)
        for k, v in one.items():
            res[k][i, r] = v
    return res


def remeasure_repose(ds: xr.Dataset, *, measure_image: bool = True, **config_changes) -> xr.Dataset:
    """Measure the stored final piles of a :func:`simulate_repose` Dataset again (e.g. after a change of
    the measurement or with other ``n_slices``/``slice_width``/``n_views``); returns a copy with the
    angle variables replaced.  Needs ``final_sphere_position`` (``store_positions=True``)."""
    if "final_sphere_position" not in ds:
        raise ValueError("the dataset has no final_sphere_position: it was simulated with store_positions=False")
    stored = json.loads(ds.attrs["config"])
    cfg = ReposeConfig(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in stored.items()})
    if config_changes:
        cfg = cfg.replace(**config_changes)
    n_runs, R = ds.sizes["run"], ds.sizes["replicate"]
    xs = ds["final_sphere_position"].values.astype(float).reshape(n_runs * R, -1, 3)
    rad = ds["sphere_radius"].values.astype(float).reshape(n_runs * R, -1)
    res = measure_piles(xs, rad, cfg, n_runs, R, measure_image)
    out = ds.copy()
    for k, v in res.items():
        out[k] = (("run", "replicate"), v, out[k].attrs if k in out else {"units": "degree"})
    out.attrs["measurement"] = json.dumps({"n_slices": cfg.n_slices, "slice_width": cfg.slice_width,
                                           "n_views": cfg.n_views, "remeasured": True})
    return out


def _angle_variables(res: dict) -> dict:
    """Name -> (dims, (n_runs, R) values, attrs) of the measured angles, heights (m) and fit R^2."""
    deg = {"units": "degree"}
    long = {"repose_angle": "repose angle, geometric (mean of flanks and slices)",
            "repose_angle_spread": "s.d. over slice flanks",
            "repose_angle_image": "repose angle from rendered slab silhouettes (photo routine)",
            "repose_angle_silhouette": "repose angle from whole-pile silhouettes (camera view)"}
    out = {}
    for name in res:
        attrs = {"units": "m"} if name == "pile_height" else {"units": "1"} if name.endswith("fit_r2") else dict(deg)
        if name in long:
            attrs["long_name"] = long[name]
        out[name] = (("run", "replicate"), res[name], attrs)
    return out


def repose_dataset(scn: LiftedCylinderBatch, state, ke, ends, fill, res, wall, store_positions, packing) -> xr.Dataset:
    """The batch's Dataset: angles, pile state, phase times, parameters, provenance attrs.

    Parameters
    ----------
    scn : LiftedCylinderBatch
        The batch; ``state`` its final state, ``ke`` (B,) J its final kinetic energy, ``ends`` phase name ->
        end time (s), ``fill`` {"top", "level"}: (B,) m, ``res`` angle name -> (n_runs, R)
        (:func:`measure_piles`), ``wall`` the batch's wall time (s), ``store_positions`` whether the final
        piles are kept, ``packing`` "shared" or "per_run".

    Returns
    -------
    xarray.Dataset
        Dims ``run``, ``replicate`` (and ``sphere``, ``xyz`` with the piles); see docs/repose.md.
    """
    cfg, n_runs, R, B = scn.cfg, scn.n_runs, scn.replicates, len(scn.copy_run)
    xs = scn.sim.sphere_positions(state)
    rad = np.asarray(scn.bodies.sphere_radius)
    pos = np.asarray(state.pos)
    on_plate = ((pos[..., 2] > -1e-3) & (np.hypot(pos[..., 0], pos[..., 1]) <= cfg.plate_extent)).sum(1)
    t_sim = float(np.asarray(state.time)[0])
    per_copy = lambda a: np.asarray(a).reshape(n_runs, R)  # noqa: E731
    data = {
        **_angle_variables(res),
        "final_kinetic_energy": (("run", "replicate"), per_copy(np.asarray(ke, float)), {"units": "J"}),
        "at_rest": (("run", "replicate"), per_copy(np.asarray(ke) < scn.ke_rest)),
        "seeds_on_plate": (("run", "replicate"), per_copy(on_plate).astype(np.int64)),
        "simulated_time": (("run",), np.full(n_runs, t_sim), {"units": "s"}),
        "fill_height": (("run", "replicate"), per_copy(fill["top"]),
                        {"units": "m", "long_name": "top of the highest seed of the settled fill in the cylinder"}),
        "fill_level": (("run", "replicate"), per_copy(fill["level"]),
                       {"units": "m", "long_name": "levelled top of the settled fill (median column top inside 0.8 "
                                                   "of the cylinder radius, jaxdem.measure.pile.fill_level)"}),
        **{f"{name}_end_time": (("run",), np.full(n_runs, t), {"units": "s"})
           for name, t in ends.items() if name != "rest"},
        "wall_seconds": (("run",), np.full(n_runs, wall / n_runs),
                         {"units": "s", "long_name": "batch wall time / runs in batch"}),
        "packing_seed": (("run", "replicate"), per_copy(np.asarray(scn.copy_seeds, np.int64)),
                         {"long_name": "random seed of the initial packing "
                                       "(jaxdem.scenarios.packing.generate_packing)"}),
    }
    if store_positions:
        data["final_sphere_position"] = (
            ("run", "replicate", "sphere", "xyz"), np.asarray(xs, np.float32).reshape(n_runs, R, -1, 3),
            {"units": "m", "long_name": "final sub-sphere centres (z up, plate at z = 0, cylinder axis at x = y = 0)"})
        data["sphere_radius"] = (("run", "replicate", "sphere"), np.asarray(rad, np.float32).reshape(n_runs, R, -1),
                                 {"units": "m", "long_name": "sub-sphere radius"})
    for name, par in PARAMETERS.items():
        data[name] = (("run",), scn.params_by_name[name], {"units": par.units, "paper_symbol": par.symbol,
                                                            "long_name": par.description})
    coords = {"run": scn.run_ids, "replicate": np.arange(R)}
    if store_positions:
        coords["xyz"] = ["x", "y", "z"]
    ds = xr.Dataset(data, coords=coords)
    t = scn.template
    ds.attrs.update({
        "title": "lifted-cylinder repose angle (jaxdem)",
        "preset": cfg.name,
        "config": json.dumps(cfg.as_dict(), sort_keys=True),
        "rolling_model": cfg.rolling_model,
        "limit_normal_force": int(bool(cfg.limit_normal_force)),
        "contact_model": f"Hertz-Mindlin no-slip, rolling friction {cfg.rolling_model!r}"
                         + (", normal force clipped at 0" if cfg.limit_normal_force else ""),
        "phases": json.dumps([dataclasses.asdict(ph) for ph in phase_protocol(cfg)]),
        "dt": scn.dt,
        "random_seeds": json.dumps(sorted(set(scn.copy_seeds))),
        "packing": packing,
        "seed_template": f"{t.name}: {t.n_spheres} spheres, volume {t.volume:.4g} m^3",
        "youngs_modulus_scale": cfg.stiffness_scale,
        "batch_wall_seconds": wall,
        "sphere_steps": int(np.asarray(state.step)[0]) * rad.shape[1] * B,
        "versions": json.dumps(versions(), sort_keys=True),
        "source": "jaxdem.scenarios.lifted_cylinder.simulate_repose",
    })
    return ds
