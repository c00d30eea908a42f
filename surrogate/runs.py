"""Tables of runs from a runs Dataset (dims ``run`` and ``replicate``, e.g. ``demcal simulate --out``).

``runs_table(ds, replicates="stack")``: one row per (run, replicate), every replicate a run of its own
(replicated points give the pure error); ``"mean"``: one row per run, each variable with a
``replicate`` dim averaged over the replicates (NaN replicates left out; a run with none stays NaN).
Variables with other dims (stored sphere positions, ...) are left out; the ``run`` (and ``replicate``)
ids are columns.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["runs_table", "REPLICATE_MODES"]

REPLICATE_MODES = ("stack", "mean")


def runs_table(ds, replicates: str = "stack") -> pd.DataFrame:
    """The runs of ``ds`` as a DataFrame (see the module docstring)."""
    if replicates not in REPLICATE_MODES:
        raise ValueError(f"replicates={replicates!r} is not known: allowed {REPLICATE_MODES}")
    if "run" not in ds.dims:
        raise ValueError(f"a runs Dataset needs a 'run' dimension, has {tuple(ds.dims)}")
    allowed = {("run",), ("run", "replicate"), ("replicate", "run")}
    names = [v for v in ds.data_vars if tuple(ds[v].dims) in allowed and ds[v].dtype.kind in "biuf"]
    sub = ds[names]
    if "replicate" in ds.dims and replicates == "mean":
        with np.errstate(all="ignore"):
            sub = sub.mean("replicate", skipna=True, keep_attrs=True)
        df = sub.to_dataframe().reset_index()
        df["replicates"] = ds.sizes["replicate"]
        return df
    if "replicate" in ds.dims:
        sub = sub.transpose("run", "replicate")
        df = sub.to_dataframe().reset_index()
        return df.sort_values(["run", "replicate"]).reset_index(drop=True)
    return sub.to_dataframe().reset_index()
