"""Engines: the codes that simulate a scenario's batches.  :data:`ENGINES` maps a name to an :class:`Engine`.

Only ``"jaxdem"`` exists: it runs the scenario's own jaxdem implementation (``Scenario.simulate``).  A
LIGGGHTS engine would be one more :class:`Engine` whose ``simulate`` writes the scenario's input, runs
LIGGGHTS and reads its piles back into the same Dataset (one entry here, or :func:`register_engine`).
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
    configuration object); ``description`` one line.
    """

    name: str
    simulate: Callable
    description: str = ""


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


#: name -> Engine
ENGINES: dict = {
    "jaxdem": Engine("jaxdem", _jaxdem_simulate, "the batched JAX DEM of this package"),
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
