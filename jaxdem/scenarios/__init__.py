"""Scenarios: the virtual tests a campaign runs (:func:`jaxdem.campaigns.run.run_campaign`).

:data:`REGISTRY` maps a scenario's name to its :class:`~jaxdem.scenarios.base.Scenario` (parameters,
configuration from a preset, the jaxdem simulation of a batch).  A new test is one module (or package)
that builds its :class:`~jaxdem.scenarios.base.Scenario` and one line in :data:`REGISTRY` below (or a
:func:`register` call, as ``tests/repose/test_scenario_registry_example.py`` does from a test).

- :mod:`jaxdem.scenarios.base`: Parameter, Scenario, Phase, ProtocolBatch, run_protocol,
  SimulationUnstable, the progress bar, provenance.
- :mod:`jaxdem.scenarios.packing`: seeded non-overlapping packings in a cylinder.
- :mod:`jaxdem.scenarios.lifted_cylinder`: the lifted-cylinder repose test (``"lifted_cylinder"``).
"""
from __future__ import annotations

from .base import Scenario
from .lifted_cylinder import SCENARIO as LIFTED_CYLINDER

__all__ = ["REGISTRY", "register", "get_scenario"]

#: name -> Scenario
REGISTRY: dict = {
    "lifted_cylinder": LIFTED_CYLINDER,
}


def register(scenario: Scenario) -> Scenario:
    """Add ``scenario`` to :data:`REGISTRY` under its name (replacing one of that name).

    Parameters
    ----------
    scenario : Scenario
        The entry.

    Returns
    -------
    Scenario
        ``scenario`` (so a module can write ``SCENARIO = register(Scenario(...))``).
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"a scenario must be a jaxdem.scenarios.base.Scenario, got {type(scenario).__name__}")
    REGISTRY[scenario.name] = scenario
    return scenario


def get_scenario(scenario) -> Scenario:
    """The registered scenario ``scenario`` (a name), or ``scenario`` itself if it is a Scenario.

    Raises
    ------
    ValueError
        An unknown name, naming the known ones.
    """
    if isinstance(scenario, Scenario):
        return scenario
    if scenario not in REGISTRY:
        raise ValueError(f"unknown scenario {scenario!r}: known {sorted(REGISTRY)}")
    return REGISTRY[scenario]
