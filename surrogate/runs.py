"""Tables of runs from a runs Dataset (dims ``run`` and ``replicate``, e.g. ``demcal simulate --out``).

``runs_table(ds, replicates="stack")``: one row per (run, replicate), every replicate a run of its own
(replicated points give the pure error); ``"mean"``: one row per run, each variable with a
``replicate`` dim averaged over the replicates (NaN replicates left out; a run with none stays NaN).
Variables with other dims (stored sphere positions, ...) are left out; the ``run`` (and ``replicate``)
ids are columns.

Piles that never came to rest (the store's ``at_rest`` variable, per run and replicate, False):
``at_rest="all"`` (default) keeps them; ``"only"`` leaves them out (``stack``: their rows; ``mean``:
the mean is over the piles at rest, the ``replicates`` column counts them, and a run with no pile at
rest is left out).  :func:`pile_summary` says which piles were not at rest, their share per run and in
all, what was left out, and (``replicates="mean"``) which runs' means are a single pile.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["runs_table", "pile_summary", "REPLICATE_MODES", "AT_REST_MODES"]

REPLICATE_MODES = ("stack", "mean")
AT_REST_MODES = ("all", "only")


def _check_modes(ds, replicates, at_rest):
    if replicates not in REPLICATE_MODES:
        raise ValueError(f"replicates={replicates!r} is not known: allowed {REPLICATE_MODES}")
    if at_rest not in AT_REST_MODES:
        raise ValueError(f"at_rest={at_rest!r} is not known: allowed {AT_REST_MODES}")
    if "run" not in ds.dims:
        raise ValueError(f"a runs Dataset needs a 'run' dimension, has {tuple(ds.dims)}")


def _rest_mask(ds):
    """``at_rest`` as a bool DataArray over (run[, replicate]) (NaN counts as not at rest), or None."""
    if "at_rest" not in ds.variables or not set(ds["at_rest"].dims) <= {"run", "replicate"}:
        return None
    a = ds["at_rest"]
    rest = a.fillna(0).astype(bool) if a.dtype.kind == "f" else a.astype(bool)
    if "replicate" in ds.dims and "replicate" not in rest.dims:
        rest = rest.broadcast_like(ds["replicate"])
    return rest.transpose("run", *(["replicate"] if "replicate" in rest.dims else []))


def runs_table(ds, replicates: str = "stack", at_rest: str = "all") -> pd.DataFrame:
    """The runs of ``ds`` as a DataFrame (see the module docstring)."""
    _check_modes(ds, replicates, at_rest)
    allowed = {("run",), ("run", "replicate"), ("replicate", "run")}
    names = [v for v in ds.data_vars if tuple(ds[v].dims) in allowed and ds[v].dtype.kind in "biuf"]
    sub = ds[names]
    rest = _rest_mask(ds) if at_rest == "only" else None
    if "replicate" in ds.dims and replicates == "mean":
        if rest is not None:
            sub = sub.assign({v: sub[v].where(rest) for v in names if "replicate" in sub[v].dims})
        with np.errstate(all="ignore"):
            sub = sub.mean("replicate", skipna=True, keep_attrs=True)
        df = sub.to_dataframe().reset_index()
        if rest is None:
            df["replicates"] = ds.sizes["replicate"]
            return df
        n_rest = rest.sum("replicate").values.astype(int)
        df["replicates"] = n_rest
        return df[n_rest > 0].reset_index(drop=True)
    if "replicate" in ds.dims:
        sub = sub.transpose("run", "replicate")
        df = sub.to_dataframe().reset_index()
        if rest is not None:
            keep = rest.to_dataframe(name="_rest").reset_index()
            df = df.merge(keep, on=["run", "replicate"])
            df = df[df.pop("_rest").to_numpy(bool)]
        return df.sort_values(["run", "replicate"]).reset_index(drop=True)
    df = sub.to_dataframe().reset_index()
    if rest is not None:
        df = df[rest.values].reset_index(drop=True)
    return df


def _ids(values):
    return [v.item() if hasattr(v, "item") else v for v in values]


def pile_summary(ds, response: str | None = None, replicates: str = "stack", at_rest: str = "all") -> dict:
    """What :func:`runs_table` with the same arguments does with the piles of ``ds``.

    Returns ``{"at_rest": {...} | None, "single_pile_means": [run, ...] | None}``: ``at_rest`` (None when
    the Dataset has no ``at_rest`` variable) has ``mode``, ``piles`` (all piles), ``piles_per_run`` (the
    replicates of a run), ``not_at_rest`` (count),
    ``share`` (of all piles), ``unrested`` ``[{"run", "replicate"}]``, ``share_by_run`` ``{run: share}``
    (the runs with a pile not at rest), ``left_out`` (piles left out: ``not_at_rest`` for ``"only"``, else
    0) and ``runs_left_out`` (``"only"``: runs without a pile at rest); ``single_pile_means``
    (``replicates="mean"`` with ``response`` in ``ds``, else None): the runs whose mean is one pile (one
    replicate with a finite ``response``, at rest where ``"only"``).
    """
    _check_modes(ds, replicates, at_rest)
    runs = _ids(ds["run"].values)
    rest = _rest_mask(ds)
    info = None
    if rest is not None:
        r2 = rest.values.reshape(len(runs), -1)
        reps = _ids(ds["replicate"].values) if "replicate" in rest.dims else [None]
        bad = ~r2
        unrested = [{"run": runs[i], "replicate": reps[j]} for i, j in zip(*np.nonzero(bad))]
        n, total = int(bad.sum()), int(bad.size)
        info = {"mode": at_rest, "piles": total, "piles_per_run": int(r2.shape[1]), "not_at_rest": n,
                "share": n / total if total else 0.0,
                "unrested": unrested,
                "share_by_run": {runs[i]: float(bad[i].mean()) for i in np.flatnonzero(bad.any(1))},
                "left_out": n if at_rest == "only" else 0,
                "runs_left_out": [runs[i] for i in np.flatnonzero(~r2.any(1))] if at_rest == "only" else []}
    single = None
    if replicates == "mean" and response is not None and response in ds.variables and "run" in ds[response].dims:
        v = ds[response]
        if "replicate" not in v.dims:
            v = v.expand_dims("replicate", axis=-1)
        v = v.transpose("run", "replicate")
        ok = np.isfinite(np.asarray(v.values, dtype=float))
        if rest is not None and at_rest == "only":
            ok &= rest.values.reshape(len(runs), -1)
        single = [runs[i] for i in np.flatnonzero(ok.sum(1) == 1)]
    return {"at_rest": info, "single_pile_means": single}
