"""Engines: the codes that simulate a scenario's batches.  :data:`ENGINES` maps a name to an :class:`Engine`.

- ``"jaxdem"``: the scenario's own jaxdem implementation (``Scenario.simulate``);
- ``"liggghts"``: LIGGGHTS 3.8, for the scenarios that have a LIGGGHTS twin (:data:`LIGGGHTS_TWINS`: the
  lifted cylinder, :func:`jaxdem.scenarios.lifted_cylinder.liggghts.simulate_repose_liggghts`): each pile a
  ``liggghts`` subprocess, read back into the same Dataset.  Its options (``liggghts``, ``liggghts_timeout``,
  ``jobs``, ``pile_dir``) come through ``engine_options`` of :func:`jaxdem.campaigns.run.run_campaign`;
  ``store_options(store)`` keeps the finished piles beside the store (``STORE.piles/``), so a rerun runs
  exactly the missing piles.

Another engine is one more :class:`Engine` here (or :func:`register_engine`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

__all__ = ["Engine", "ENGINES", "register_engine", "get_engine"]


@dataclass(frozen=True)
class Engine:
    """A simulation code.

    ``name``; ``simulate(scenario, params, *, preset, replicates, seed, dt, run_ids, progress, **options)``
    -> ``xarray.Dataset`` with dims ``run``, ``replicate`` (``scenario`` a
    :class:`~jaxdem.scenarios.base.Scenario`, ``params`` name -> (n_runs,) arrays, ``preset`` its
    configuration object; ``options`` the scenario's and the engine's options); ``description`` one line;
    ``store_options(store)`` (optional) -> engine options a campaign derives from its store path;
    ``check(scenario, cfg)`` (optional) refuses, before anything runs, a scenario or configuration the
    engine cannot simulate (ValueError, one line).
    """

    name: str
    simulate: Callable
    description: str = ""
    store_options: Callable | None = None
    check: Callable | None = None


def _jaxdem_simulate(scenario, params: dict, **kw):
    """The scenario's jaxdem implementation (``scenario.simulate``) on one batch.

    Parameters
    ----------
    scenario : Scenario
        The registry entry.
    params : dict
        Name -> (n_runs,) arrays.
    **kw
        ``preset``, ``replicates``, ``seed``, ``dt``, ``run_ids``, ``progress`` and the scenario's options.

    Returns
    -------
    xarray.Dataset
        Dims ``run``, ``replicate``.
    """
    if scenario.simulate is None:
        raise ValueError(f"scenario {scenario.name!r} has no jaxdem implementation")
    return scenario.simulate(params, **kw)


#: scenario name -> the module of its LIGGGHTS twin (imported when used), which defines
#: ``simulate(params, **kw) -> Dataset`` and ``check_config(cfg)``
LIGGGHTS_TWINS = {"lifted_cylinder": "jaxdem.scenarios.lifted_cylinder.liggghts"}


def _liggghts_twin(scenario):
    """The LIGGGHTS twin module of ``scenario``, or ValueError naming the scenarios that have one."""
    import importlib

    if scenario.name not in LIGGGHTS_TWINS:
        raise ValueError(f"scenario {scenario.name!r} has no LIGGGHTS twin: engine 'liggghts' runs "
                         f"{sorted(LIGGGHTS_TWINS)}")
    return importlib.import_module(LIGGGHTS_TWINS[scenario.name])


def _liggghts_simulate(scenario, params: dict, **kw):
    """The scenario's LIGGGHTS twin on one batch (each pile a ``liggghts`` subprocess).

    Parameters
    ----------
    scenario : Scenario
        The registry entry (one of :data:`LIGGGHTS_TWINS`).
    params : dict
        Name -> (n_runs,) arrays.
    **kw
        As :func:`_jaxdem_simulate`, plus ``liggghts`` (the executable), ``liggghts_timeout`` (s per pile),
        ``jobs`` (piles at once), ``pile_dir`` (where finished piles are kept).

    Returns
    -------
    xarray.Dataset
        The same layout as the jaxdem engine's, ``engine="liggghts"`` in the attrs.
    """
    return _liggghts_twin(scenario).simulate(params, **kw)


def _liggghts_check(scenario, cfg) -> None:
    """Refuse a scenario without a twin, or a configuration LIGGGHTS cannot express (one line)."""
    _liggghts_twin(scenario).check_config(cfg)


def _liggghts_store_options(store) -> dict:
    """The finished piles of a campaign are kept beside its store, in ``STORE.piles/``."""
    from pathlib import Path

    store = Path(store)
    return {"pile_dir": str(store.with_name(store.name + ".piles"))}


#: name -> Engine
ENGINES: dict = {
    "jaxdem": Engine("jaxdem", _jaxdem_simulate, "the batched JAX DEM of this package"),
    "liggghts": Engine("liggghts", _liggghts_simulate, "LIGGGHTS 3.8, one subprocess per pile",
                       store_options=_liggghts_store_options, check=_liggghts_check),
}


def register_engine(engine: Engine) -> Engine:
    """Add ``engine`` to :data:`ENGINES` under its name; returns it."""
    ENGINES[engine.name] = engine
    return engine


def get_engine(name: str) -> Engine:
    """The engine ``name``.

    Raises
    ------
    ValueError
        An unknown engine, naming the known ones.
    """
    if name not in ENGINES:
        raise ValueError(f"unknown engine {name!r}: known {sorted(ENGINES)}")
    return ENGINES[name]
