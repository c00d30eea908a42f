"""The calibration parameters of the lifted-cylinder test (Tao et al. 2023): the registry :data:`PARAMETERS`.

Parameters (the same names in the API, ``demcal simulate --set``, designs and datasets; SI units):

=====================  ========  ===========================================  =============
name                   paper     meaning                                      default
=====================  ========  ===========================================  =============
poisson_ratio          S1        Poisson's ratio of the seed                  0.481 (measured)
density                S2        seed density, kg/m^3                         1085 (measured)
youngs_modulus         S3        seed Young's modulus, Pa                     29.8e6 (measured)
restitution_pp         S4        restitution seed-seed                        0.125
friction_pw            S5        static friction seed-steel                   0.310
friction_pp            S6        static friction seed-seed                    0.424
rolling_friction_pp    S7        rolling friction seed-seed                   0.085
restitution_pw         S8        restitution seed-steel                       0.39
rolling_friction_pw    S9        rolling friction seed-steel                  0.125
=====================  ========  ===========================================  =============

Defaults: the measured material values, the paper's calibrated optimum for S5-S7, and the centre point
of the paper's Plackett-Burman design (Table 2, rows 2/8/14) for the other contact parameters.  The
steel is :meth:`jaxdem.physics.materials.Material.steel`.  Note the paper's Table 1 gives Young's modulus in MPa;
here it is in Pa.
"""
from __future__ import annotations

import math

from ..base import Parameter, check_parameters

__all__ = ["PARAMETERS", "PAPER_SYMBOLS", "DEFAULTS", "parameter_table", "validate_parameters"]

PARAMETERS = {
    p.name: p
    for p in [
        Parameter("poisson_ratio", "S1", "1", 0.481, -1.0, 0.5, True, True, "Poisson's ratio of the seed"),
        Parameter("density", "S2", "kg m-3", 1085.0, 0.0, math.inf, True, True, "seed density"),
        Parameter("youngs_modulus", "S3", "Pa", 29.8e6, 0.0, math.inf, True, True, "seed Young's modulus"),
        Parameter("restitution_pp", "S4", "1", 0.125, 0.0, 1.0, True, False, "restitution seed-seed"),
        Parameter("friction_pw", "S5", "1", 0.310, 0.0, math.inf, False, True, "static friction seed-steel"),
        Parameter("friction_pp", "S6", "1", 0.424, 0.0, math.inf, False, True, "static friction seed-seed"),
        Parameter("rolling_friction_pp", "S7", "1", 0.085, 0.0, math.inf, False, True, "rolling friction seed-seed"),
        Parameter("restitution_pw", "S8", "1", 0.39, 0.0, 1.0, True, False, "restitution seed-steel"),
        Parameter("rolling_friction_pw", "S9", "1", 0.125, 0.0, math.inf, False, True, "rolling friction seed-steel"),
    ]
}
PAPER_SYMBOLS = {p.symbol: p.name for p in PARAMETERS.values()}
DEFAULTS = {p.name: p.default for p in PARAMETERS.values()}

PAPER_SYMBOLS = {p.symbol: p.name for p in PARAMETERS.values()}
DEFAULTS = {p.name: p.default for p in PARAMETERS.values()}


def parameter_table():
    """The parameters as a table.

    Returns
    -------
    pandas.DataFrame
        Index ``name``; columns symbol, units, default, allowed range (text), description.
    """
    import pandas as pd

    rows = [dict(name=p.name, symbol=p.symbol, units=p.units, default=p.default, allowed=p.allowed,
                 description=p.description) for p in PARAMETERS.values()]
    return pd.DataFrame(rows).set_index("name")


def validate_parameters(params: dict) -> dict:
    """Complete ``params`` with :data:`DEFAULTS` and check the ranges (:func:`~jaxdem.scenarios.base.check_parameters`).

    Parameters
    ----------
    params : dict
        Name -> scalar or (n_runs,) array (SI units).

    Returns
    -------
    dict
        Name -> float64 array (n_runs,) of all nine parameters.

    Raises
    ------
    ValueError
        Unknown names, mismatched lengths and out-of-range values, naming the parameter, value and range.
    """
    return check_parameters(PARAMETERS, params)
