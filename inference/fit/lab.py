"""The lab a calibration is fitted to: observed piles, read from what a user holds.

:func:`read_lab` takes any of

* a CSV of per-pile measurements: one row per lab pile, columns named like the runs store's variables
  (``repose_angle``, ``repose_angle_image``, ``repose_angle_silhouette``, ``bulk_density``, ``pile_height``,
  ``pile_base_radius``, ... :data:`inference.fit.observables.OBSERVABLES`); other columns are ignored and a
  column ``at_rest`` drops the piles that are not at rest;
* a runs store of lab piles (``demcal simulate --out``, jaxdem or LIGGGHTS): every pile (run x replicate);
* an observation Dataset (``demcal observe``): summaries only (``<q>_mean``, ``_sd``, ``_n``); its photo
  ``repose_angle`` is the simulated ``photo_angle`` (default the whole-pile silhouette, as a side photo);
* a folder of pile files (LIGGGHTS dumps, CSVs of spheres: the ``demcal measure-pile`` formats), each
  measured with the scenario's own measurement of the preset (:func:`measure_piles`), in the scenario's frame
  (plate at z = 0, cylinder axis at x = y = 0).

and returns a :class:`Lab`: per observable the mean, the s.d. of one pile (ddof 1), the number of piles, and
the per-pile values where the lab has them (for the correlation of the observables of one pile).  A lab of
one pile has no scatter: its s.d. must be stated (``stated_sd``), and :class:`Lab` says so in its notes.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import xarray as xr

from .observables import OBSERVABLES

__all__ = ["Lab", "read_lab", "lab_from_values"]

#: run-store sources that are lifted-cylinder piles (jaxdem, LIGGGHTS)
_STORE_SOURCES = ("simulate_repose", "liggghts", "lifted_cylinder")


@dataclass
class Lab:
    """Observed piles: ``mean``, ``sd`` (one pile), ``n`` per observable; ``values`` (piles, observables) or None."""

    observables: tuple
    mean: np.ndarray
    sd: np.ndarray
    n: np.ndarray
    values: np.ndarray | None
    source: str
    kind: str
    preset: str | None = None
    engine: str | None = None
    notes: list = field(default_factory=list)
    #: observables whose s.d. of one pile is stated (``--lab-sd``), not estimated from the lab's piles
    stated: tuple = ()

    @property
    def n_piles(self) -> int:
        return int(np.max(self.n)) if len(self.n) else 0

    def select(self, names, stated_sd: dict | None = None) -> "Lab":
        """The lab restricted to ``names`` with the stated s.d.s applied; ValueError where an s.d. is missing."""
        idx = [self.observables.index(n) for n in names]
        sd, notes = self.sd[idx].copy(), list(self.notes)
        stated = tuple(n for n in names if n in self.stated or n in (stated_sd or {}))
        for j, n in enumerate(names):
            if n in (stated_sd or {}):
                had = f"{sd[j]:.4g} from the lab's piles" if np.isfinite(sd[j]) else "none in the lab"
                sd[j] = float(stated_sd[n])
                notes.append(f"{n}: s.d. of one pile stated as {sd[j]:g} {OBSERVABLES[n].units} ({had})")
        missing = [n for j, n in enumerate(names) if not np.isfinite(sd[j])]
        if missing:
            k = int(self.n[idx][[names.index(m) for m in missing][0]])
            raise ValueError(f"the lab gives no scatter for {missing[0]!r} ({k} pile(s)): state its s.d. of one "
                             f"pile with --lab-sd {missing[0]}=SD")
        values = None if self.values is None else self.values[:, idx]
        return Lab(tuple(names), self.mean[idx], sd, self.n[idx], values, self.source, self.kind, self.preset,
                   self.engine, notes, stated)

    def to_dataset(self) -> xr.Dataset:
        """The lab as a Dataset: per observable ``<q>_mean``, ``<q>_sd``, ``<q>_n`` and the piles (dim ``pile``)."""
        ds = xr.Dataset()
        for j, q in enumerate(self.observables):
            u = {"units": OBSERVABLES[q].units}
            if self.values is not None:
                ds[q] = ("pile", self.values[:, j], {**u, "long_name": OBSERVABLES[q].long_name})
            ds[f"{q}_mean"] = ((), float(self.mean[j]), u)
            ds[f"{q}_sd"] = ((), float(self.sd[j]), {**u, "long_name": "s.d. of one pile"})
            ds[f"{q}_n"] = ((), int(self.n[j]))
        ds.attrs.update(title="lab piles of a calibration", source=self.source, kind=self.kind,
                        preset=str(self.preset), engine=str(self.engine), notes="; ".join(self.notes) or "none")
        return ds


def lab_from_values(values: dict, source: str, kind: str, preset=None, engine=None, notes=None) -> Lab:
    """A :class:`Lab` from per-pile values ``{observable: (piles,)}`` (NaN: not measured on that pile)."""
    names = tuple(n for n in OBSERVABLES if n in values)
    if not names:
        raise ValueError(f"{source}: no observable found; expected columns such as {', '.join(OBSERVABLES)}")
    V = np.column_stack([np.asarray(values[n], float) for n in names])
    if V.shape[0] < 1:
        raise ValueError(f"{source}: no lab pile")
    ok = np.isfinite(V)
    n = ok.sum(0)
    mean = np.array([V[ok[:, j], j].mean() if n[j] else np.nan for j in range(len(names))])
    sd = np.array([V[ok[:, j], j].std(ddof=1) if n[j] > 1 else np.nan for j in range(len(names))])
    keep = n > 0
    notes = list(notes or [])
    if V.shape[0] == 1:
        notes.append("one lab pile: no scatter measured, the s.d. of each observable is stated (--lab-sd)")
    idx = np.flatnonzero(keep)
    return Lab(tuple(names[i] for i in idx), mean[idx], sd[idx], n[idx], V[:, idx], source, kind, preset, engine,
               notes)


def read_lab(path, *, preset=None, photo_angle: str = "repose_angle_silhouette", config: dict | None = None) -> Lab:
    """The lab at ``path`` (see the module docstring); ValueError or FileNotFoundError in one line."""
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"--lab {path}: no such file or folder")
    if p.is_dir():
        return _from_pile_files(p, preset, config or {})
    if p.suffix.lower() == ".csv":
        return _from_csv(p)
    if p.suffix.lower() in (".nc", ".nc4", ".netcdf"):
        ds = _open(p)
        if "run" in ds.dims and "replicate" in ds.dims:
            return _from_store(ds, p)
        if any(str(v).endswith("_mean") for v in ds.data_vars):
            return _from_observations(ds, p, photo_angle)
        raise ValueError(f"--lab {path}: neither a runs store (dims run, replicate) nor an observation Dataset "
                         "(<q>_mean variables)")
    raise ValueError(f"--lab {path}: unknown kind of file (allowed: a .csv of piles, a .nc store or observation "
                     "Dataset, a folder of pile files)")


def _open(p: Path) -> xr.Dataset:
    from jaxdem.campaigns.store import CampaignError, read_netcdf

    try:
        return read_netcdf(p)
    except CampaignError as exc:
        raise ValueError(str(exc).splitlines()[0]) from None


def _from_csv(p: Path) -> Lab:
    import pandas as pd

    try:
        df = pd.read_csv(p)
    except Exception as exc:  # pandas raises many kinds for a bad CSV
        raise ValueError(f"--lab {p}: cannot be read as CSV ({str(exc).splitlines()[0]})") from None
    notes = []
    if "at_rest" in df:
        rest = df["at_rest"].astype(str).str.lower().isin(["true", "1", "1.0"])
        if (~rest).any():
            notes.append(f"{int((~rest).sum())} lab pile(s) not at rest left out")
        df = df[rest.to_numpy()]
    values = {}
    for c in df.columns:
        if c in OBSERVABLES:
            v = pd.to_numeric(df[c], errors="coerce")
            if v.isna().any() and df[c].notna().all():
                raise ValueError(f"--lab {p}: column {c!r} has values that are not numbers")
            values[c] = v.to_numpy(float)
    return lab_from_values(values, str(p), "csv", notes=notes)


def _from_store(ds: xr.Dataset, p: Path) -> Lab:
    if not any(s in str(ds.attrs.get("source", "")) for s in _STORE_SOURCES):
        raise ValueError(f"--lab {p}: not a lifted-cylinder runs store (source {ds.attrs.get('source', 'none')!r})")
    from inference.virtual.lab import settled_bulk_density

    values = {}
    for q in OBSERVABLES:
        if q == "bulk_density" and q not in ds and "sphere_radius" in ds:
            values[q] = settled_bulk_density(ds).values.reshape(-1)
        elif q in ds:
            values[q] = np.asarray(ds[q].values, float).reshape(-1)
    notes = []
    if "at_rest" in ds:
        rest = np.asarray(ds["at_rest"].values, bool).reshape(-1)
        if (~rest).any():
            notes.append(f"{int((~rest).sum())} lab pile(s) not at rest left out")
        values = {k: v[rest] for k, v in values.items()}
    engine = str(ds.attrs.get("engine", "jaxdem"))
    return lab_from_values(values, str(p), "store", preset=str(ds.attrs.get("preset")), engine=engine, notes=notes)


def _from_observations(ds: xr.Dataset, p: Path, photo_angle: str) -> Lab:
    if photo_angle not in OBSERVABLES:
        raise ValueError(f"--photo-angle {photo_angle!r} is not an observable; allowed: {', '.join(OBSERVABLES)}")
    names, mean, sd, n, notes = [], [], [], [], []
    for v in ds.data_vars:
        q = str(v)[: -len("_mean")] if str(v).endswith("_mean") else None
        sim = photo_angle if q == "repose_angle" else q
        if sim not in OBSERVABLES or sim in names:
            continue
        names.append(sim)
        mean.append(float(ds[v]))
        sd.append(float(ds[f"{q}_sd"]) if f"{q}_sd" in ds else np.nan)
        n.append(int(ds[f"{q}_n"]) if f"{q}_n" in ds else 1)
        if q != sim:
            notes.append(f"the lab's photo {q} is compared with the simulated {sim}")
    if not names:
        raise ValueError(f"--lab {p}: the observation Dataset has no pile observable (e.g. repose_angle_mean)")
    if not np.all(np.isfinite(mean)):
        raise ValueError(f"--lab {p}: an observed mean is not a finite number")
    return Lab(tuple(names), np.array(mean), np.array(sd), np.array(n), None, str(p), "observations",
               notes=notes + ["summaries only: the observables' correlation comes from the simulated piles"])


def _from_pile_files(p: Path, preset, config: dict) -> Lab:
    from jaxdem.measure.pilefiles import read_pile
    from jaxdem.scenarios.lifted_cylinder.config import resolve_config
    from jaxdem.scenarios.lifted_cylinder.dataset import measure_piles

    files = sorted(f for f in p.iterdir() if f.is_file() and not f.name.startswith("."))
    if not files:
        raise ValueError(f"--lab {p}: the folder holds no pile file")
    piles = []
    for f in files:
        try:
            piles.append(read_pile(f))
        except (ValueError, OSError) as exc:
            raise ValueError(str(exc).splitlines()[0] if str(exc) else f"{f}: cannot be read") from None
    cfg = resolve_config(preset or "tiny", **config)
    values: dict = {}
    for pos, rad in piles:
        res = measure_piles(np.asarray(pos)[None], np.asarray(rad)[None], cfg, 1, 1)
        for k, v in res.items():
            if k in OBSERVABLES:
                values.setdefault(k, []).append(float(v[0, 0]))
    return lab_from_values(values, str(p), "piles", preset=cfg.name,
                           notes=[f"{len(files)} pile files measured with the {cfg.name} preset's measurement"])
