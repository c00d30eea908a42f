"""Evaluation of a steepest-ascent series against a measured target (Tao et al. 2023, Table 4).

``ascent_table(table, factor_names, response, target)`` returns a DataFrame with the
settings, the response, the signed and absolute relative error in percent
(``100 * (y - target) / target``) and the index of the best run (smallest absolute
relative error), which the classical procedure takes as the centre of the next design,
with its neighbours as the low/high levels (see :func:`bracket_levels`).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import pandas as pd

from .coding import Factor
from .rsm import table_to_arrays

__all__ = ["ascent_table", "bracket_levels"]


def ascent_table(table, factor_names: Sequence[str], response: str, target: float) -> pd.DataFrame:
    """Relative error (%) of each run of a path against ``target``; adds a boolean ``best`` column."""
    target = float(target)
    if not np.isfinite(target) or target == 0:
        raise ValueError(f"target must be a finite non-zero number, got {target!r}")
    dummy = [Factor(n, 0.0, 1.0) for n in factor_names]
    X, y = table_to_arrays(table, dummy, response)
    df = pd.DataFrame(X, columns=list(factor_names))
    if hasattr(table, "run"):
        df.index = pd.Index(np.asarray(table["run"].values), name="run")
    else:
        df.index = pd.RangeIndex(1, len(df) + 1, name="run")
    df[response] = y
    df["relative_error_signed_percent"] = 100.0 * (y - target) / target
    df["relative_error_percent"] = np.abs(df["relative_error_signed_percent"])
    df["best"] = False
    df.iloc[int(np.argmin(df["relative_error_percent"].to_numpy())), df.columns.get_loc("best")] = True
    return df


def bracket_levels(ascent: pd.DataFrame, factor_names: Sequence[str], at_end: str = "error") -> list[Factor]:
    """Factors for the next design: the best run is the centre, its neighbours the low/high levels.

    When the best run is the first or last of the path there is no bracket: ``at_end="error"`` raises
    ValueError; ``"clip"`` takes the end run and its one neighbour as the levels (the box then has the
    best run at its edge: extend the path to centre it).
    """
    if at_end not in ("error", "clip"):
        raise ValueError(f"at_end must be 'error' or 'clip', got {at_end!r}")
    i = int(np.flatnonzero(ascent["best"].to_numpy())[0])
    if len(ascent) < 2:
        raise ValueError("a path of one run cannot bracket the best run")
    lo_i, hi_i = i - 1, i + 1
    if i == 0 or i == len(ascent) - 1:
        if at_end == "error":
            raise ValueError("the best run is at the end of the path: extend the path before bracketing")
        lo_i, hi_i = (0, 1) if i == 0 else (i - 1, i)
    out = []
    for n in factor_names:
        a, b = float(ascent[n].iloc[lo_i]), float(ascent[n].iloc[hi_i])
        out.append(Factor(n, min(a, b), max(a, b)))
    return out
