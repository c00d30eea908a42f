"""Designs: a table of parameter sets, one row per run (CSV, netCDF, DataFrame, dict or Dataset), read into
an ``xarray.Dataset`` with dim ``run`` (:func:`load_design`)."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

import numpy as np
import pandas as pd
import xarray as xr

from .store import CampaignError, read_netcdf

__all__ = ["load_design"]


def load_design(design, *, allowed: Iterable[str] | None = None, defaults: dict | None = None) -> xr.Dataset:
    """Read a design into an ``xarray.Dataset`` with dim ``run`` and one float variable per parameter.

    ``allowed``: the parameter names accepted (an unknown column is an error naming it and the allowed
    ones).  ``defaults``: values for parameters the design does not set (added as constant columns).
    """
    if isinstance(design, (str, os.PathLike)):
        path = Path(design)
        if not path.exists():
            raise FileNotFoundError(f"design file not found: {path}")
        if path.suffix.lower() in (".nc", ".nc4", ".netcdf"):
            design = read_netcdf(path)
        else:
            try:
                design = pd.read_csv(path, comment="#", skipinitialspace=True)
            except Exception as exc:  # pandas raises many kinds
                raise CampaignError(f"cannot read design CSV {path}: {exc}") from exc
    if isinstance(design, dict):
        design = pd.DataFrame(design)
    if isinstance(design, xr.Dataset):
        if "run" not in design.dims:
            raise CampaignError(f"design Dataset needs a 'run' dimension, has {tuple(design.dims)}")
        df = design.to_dataframe().reset_index()
        df = df[[c for c in df.columns if c == "run" or c in design.data_vars]]
    elif isinstance(design, pd.DataFrame):
        df = design.copy()
    else:
        raise CampaignError(f"a design must be a CSV/netCDF path, DataFrame, dict or Dataset, got {type(design)}")
    df.columns = [str(c).strip() for c in df.columns]
    if len(df) == 0:
        raise CampaignError("the design has no rows")
    if "run" in df.columns:
        runs = df.pop("run").to_numpy()
        if len(set(runs.tolist())) != len(runs):
            raise CampaignError("the design's run ids are not unique")
        try:
            runs = runs.astype(np.int64)
        except (TypeError, ValueError) as exc:
            raise CampaignError(f"run ids must be integers, got {runs[:3]}...") from exc
    else:
        runs = np.arange(len(df), dtype=np.int64)
    if allowed is not None:
        allowed = list(allowed)
        bad = [c for c in df.columns if c not in allowed]
        if bad:
            raise CampaignError(f"unknown parameter(s) {bad} in the design; allowed: {allowed}")
    for c in df.columns:
        try:
            df[c] = pd.to_numeric(df[c]).astype(float)
        except (TypeError, ValueError) as exc:
            raise CampaignError(f"design column {c!r} is not numeric") from exc
        if not np.all(np.isfinite(df[c].to_numpy())):
            raise CampaignError(f"design column {c!r} has missing or non-finite values")
    for k, v in (defaults or {}).items():
        if k not in df.columns:
            df[k] = float(v)
    ds = xr.Dataset({c: ("run", df[c].to_numpy()) for c in df.columns}, coords={"run": runs})
    return ds
