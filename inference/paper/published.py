"""The paper's numbers: the measured repose angle (an input) and the published outputs of Tao et al. (2023).

``PAPER`` holds Tables 3, 4, 6, Eq. 6, the fit statistics, the optimum and the verification as printed
(strings keep the printed precision): reference values for the comparison only; every reproduced number
is computed from the input tables (:mod:`surrogate.paper_data`).
"""
from __future__ import annotations

from surrogate import paper_data

__all__ = ["MEASURED_REPOSE_ANGLE", "BBD_NAMES", "SYMBOL", "PAPER", "matches_printed"]

#: The measured (physical) repose angle of the paper, deg: the target of the calibration (an input).
MEASURED_REPOSE_ANGLE = 25.34
#: The three factors of the steepest ascent and the Box-Behnken design (S5, S6, S7).
BBD_NAMES = ["friction_pw", "friction_pp", "rolling_friction_pp"]
#: Parameter name -> the paper's symbol (``friction_pw`` -> ``S5``).
SYMBOL = {v: k for k, v in paper_data.PARAMETER_SYMBOLS.items()}

# Published outputs, as printed (strings keep the printed precision).  Reference values only.
PAPER = {
    "table3": {  # factor: (SS, F, p)
        "poisson_ratio": ("1.18", "0.73", "0.4564"), "density": ("0.55", "0.34", "0.6022"),
        "youngs_modulus": ("8.57", "5.29", "0.105"), "restitution_pp": ("1.69", "1.04", "0.3825"),
        "friction_pw": ("25.23", "15.58", "0.029"), "friction_pp": ("134.54", "83.06", "0.0028"),
        "rolling_friction_pp": ("69.70", "43.03", "0.0072"), "restitution_pw": ("1.54", "0.95", "0.4013"),
        "rolling_friction_pw": ("3.06", "1.89", "0.263"), "dummy_1": ("4.44", "2.74", "0.1963"),
        "dummy_2": ("2.54", "1.57", "0.2993"),
    },
    "table4_relative_error": ["13.97", "4.70", "1.30", "3.10", "24.60", "36.90"],
    "table6": {  # source (coded term, A=S5 B=S6 C=S7): (SS, df, MS, F, p)
        "Model": ("32.6", "9", "3.62", "27.81", "0.0001"),
        "A": ("8.72", "1", "8.72", "66.92", "<0.0001"), "B": ("5.92", "1", "5.92", "45.43", "0.0003"),
        "C": ("8.38", "1", "8.38", "64.38", "<0.0001"), "B:C": ("0.83", "1", "0.83", "6.36", "0.0397"),
        "A:B": ("0.15", "1", "0.15", "1.17", "0.3156"), "A:C": ("1.24", "1", "1.24", "9.55", "0.0176"),
        "A^2": ("3.04", "1", "3.04", "23.35", "0.0019"), "B^2": ("0.27", "1", "0.27", "2.07", "0.1938"),
        "C^2": ("3.84", "1", "3.84", "29.47", "0.0010"), "Residual": ("0.91", "7", "0.13", None, None),
        "Lack of Fit": ("0.85", "3", "0.28", "17.63", "0.009"), "Pure Error": ("0.064", "4", "0.016", None, None),
        "Cor Total": ("33.51", "16", None, None, None),
    },
    "fit": {"r2": "0.9728", "adj_r2": "0.9378", "cv_percent": "1.36"},
    "eq6": {"Intercept": "25.74", "A": "1.04", "B": "0.86", "C": "1.02", "A:B": "-0.20", "A:C": "0.56",
            "B:C": "0.45", "A^2": "0.85", "B^2": "-0.25", "C^2": "0.95"},
    "optimum": {"friction_pw": "0.310", "friction_pp": "0.424", "rolling_friction_pp": "0.085"},
    "verification": {"simulated_mean": "25.48", "relative_error_percent": "0.54"},
}


def _decimals(s: str) -> int:
    s = s.lstrip("<")
    return len(s.split(".")[1]) if "." in s else 0


def matches_printed(value: float, printed: str | None) -> bool | None:
    """Does ``value`` round to the printed number?

    Parameters
    ----------
    value : float
        The reproduced number.
    printed : str or None
        The number as printed (its decimals give the precision); ``"<x"`` means value < x.

    Returns
    -------
    bool or None
        None where nothing was printed.
    """
    if printed is None:
        return None
    if printed.startswith("<"):
        return bool(value < float(printed[1:]))
    return bool(abs(value - float(printed)) <= 0.5 * 10 ** (-_decimals(printed)) + 1e-9)
