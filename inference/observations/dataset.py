"""The observation Dataset the calibration conditions on.

:func:`paper_observations` builds it from the values Tao et al. (2023) report
(shipped as ``data/tao2023_observations.csv``); :func:`observations_from_csv`
builds the same Dataset from a user's CSV of raw replicate measurements and/or
summaries. All variables are 0-d (scalars) with ``units``, ``long_name``,
``source`` and ``method`` in their attrs:

================================  =========  =============================================
variable                          units      meaning
================================  =========  =============================================
repose_angle_mean/_sd/_se/_n      degree     repose angle of the lifted-cylinder pile
friction_pw, _sd, _se, _n         1          static friction seed-steel (plate/wall)
friction_pp, _sd, _se, _n         1          static friction seed-seed
density                           kg m-3     particle density
thousand_grain_weight             kg         mass of 1000 seeds
moisture_content                  1          dry basis (0.068 = 6.8 %), Eq. 1
poisson_ratio                     1          Eq. 2
youngs_modulus                    Pa         elastic modulus, Eq. 3
shear_modulus                     Pa         Eq. 4 (derived from E and nu if not given)
seed_length/_width/_thickness     m          maximum triaxial size
seed_mass                         kg         derived: thousand-grain weight / 1000
seed_volume                       m3         derived: seed_mass / density
seed_equivalent_diameter          m          derived: sphere of the same volume
================================  =========  =============================================

Each property ``q`` other than the repose angle also has ``q_sd`` (sample
standard deviation of single measurements, NaN when not reported), ``q_se``
(standard error of the mean) and ``q_n`` (number of repetitions, 0 if unknown).
The repose angle is the calibration target: its statistics are named
``repose_angle_mean``, ``repose_angle_sd``, ``repose_angle_se`` and
``repose_angle_n``. The paper reports no standard deviations: they are NaN
with a note in attrs; pass your own (``paper_observations(repose_angle_sd=...)``
or :func:`with_repose_angle`).
"""
from __future__ import annotations

import hashlib
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from .properties import (Summary, elastic_modulus, equivalent_sphere_diameter, friction_from_tilt,
                         moisture_content_dry_basis, poisson_ratio, seed_mass, seed_volume, shear_modulus, summarize)

__all__ = [
    "QUANTITIES",
    "paper_observations",
    "observations_from_csv",
    "observations_from_table",
    "with_repose_angle",
    "observations_table",
    "PAPER_CSV",
]

PAPER_REFERENCE = (
    "Tao C., Mo Z., Lu F., Li Z., Su D., Zhang Y. (2023). Measurement of physical property parameters and "
    "simulative calibration of DEM parameters for green onion seeds. INMATEH Agricultural Engineering 70, "
    "doi:10.35633/inmateh-70-13"
)
PAPER_CSV = "tao2023_observations.csv"

# unit name -> (dimension, factor to the SI/stored unit)
_UNITS = {
    "deg": ("angle", 1.0), "degree": ("angle", 1.0), "degrees": ("angle", 1.0), "°": ("angle", 1.0),
    "1": ("ratio", 1.0), "": ("ratio", 1.0), "-": ("ratio", 1.0), "fraction": ("ratio", 1.0),
    "%": ("ratio", 0.01), "percent": ("ratio", 0.01),
    "kg": ("mass", 1.0), "g": ("mass", 1e-3), "mg": ("mass", 1e-6),
    "m": ("length", 1.0), "mm": ("length", 1e-3), "um": ("length", 1e-6), "cm": ("length", 1e-2),
    "pa": ("pressure", 1.0), "kpa": ("pressure", 1e3), "mpa": ("pressure", 1e6), "gpa": ("pressure", 1e9),
    "n/mm^2": ("pressure", 1e6), "n/mm2": ("pressure", 1e6),
    "kg/m^3": ("density", 1.0), "kg/m3": ("density", 1.0), "kg m-3": ("density", 1.0),
    "g/cm^3": ("density", 1e3), "g/cm3": ("density", 1e3),
}
_STORED_UNITS = {"angle": "degree", "ratio": "1", "mass": "kg", "length": "m", "pressure": "Pa", "density": "kg m-3"}

# quantities a CSV may contain: name -> (dimension, long name)
QUANTITIES = {
    "repose_angle": ("angle", "repose angle of the pile (lifted cylinder)"),
    "friction_pw": ("ratio", "static friction coefficient seed-steel"),
    "friction_pp": ("ratio", "static friction coefficient seed-seed"),
    "tilt_angle_pw": ("angle", "sliding tilt angle seed board on steel (raw, gives friction_pw)"),
    "tilt_angle_pp": ("angle", "sliding tilt angle seed on seed surface (raw, gives friction_pp)"),
    "density": ("density", "particle density"),
    "thousand_grain_weight": ("mass", "thousand-grain weight"),
    "moisture_content": ("ratio", "moisture content, dry basis"),
    "wet_mass": ("mass", "sample mass before drying (raw, gives moisture_content)"),
    "dry_mass": ("mass", "sample mass after drying (raw, gives moisture_content)"),
    "poisson_ratio": ("ratio", "Poisson's ratio"),
    "width_before": ("length", "seed width before loading (raw, gives poisson_ratio)"),
    "width_after": ("length", "seed width after loading (raw, gives poisson_ratio)"),
    "thickness_before": ("length", "seed thickness before loading (raw, gives poisson_ratio)"),
    "thickness_after": ("length", "seed thickness after loading (raw, gives poisson_ratio)"),
    "youngs_modulus": ("pressure", "elastic (Young's) modulus"),
    "stress": ("pressure", "maximum compressive stress (raw, gives youngs_modulus)"),
    "strain": ("ratio", "line strain at that stress (raw, gives youngs_modulus)"),
    "shear_modulus": ("pressure", "shear modulus"),
    "seed_length": ("length", "seed length (maximum)"),
    "seed_width": ("length", "seed width (maximum)"),
    "seed_thickness": ("length", "seed thickness (maximum)"),
}
_RAW_INPUTS = {
    "friction_pw": (("tilt_angle_pw",), "Eq. 5: mu = tan(beta)"),
    "friction_pp": (("tilt_angle_pp",), "Eq. 5: mu = tan(beta)"),
    "moisture_content": (("wet_mass", "dry_mass"), "Eq. 1: (wet - dry) / dry"),
    "poisson_ratio": (("width_before", "width_after", "thickness_before", "thickness_after"),
                      "Eq. 2: |Q1 - Q2| / |S1 - S2|"),
    "youngs_modulus": (("stress", "strain"), "Eq. 3: E = stress / strain"),
}
_OUTPUTS = ["repose_angle", "friction_pw", "friction_pp", "density", "thousand_grain_weight", "moisture_content",
            "poisson_ratio", "youngs_modulus", "shear_modulus", "seed_length", "seed_width", "seed_thickness"]
_DERIVED_LONG = {
    "shear_modulus": "shear modulus",
    "seed_mass": "mass of one seed",
    "seed_volume": "volume of one seed",
    "seed_equivalent_diameter": "diameter of the sphere with the seed's volume",
}


def _unit(quantity: str, units) -> tuple[str, float]:
    dim = QUANTITIES[quantity][0]
    key = "" if units is None or (isinstance(units, float) and np.isnan(units)) else str(units).strip().lower()
    if key not in _UNITS or _UNITS[key][0] != dim:
        allowed = sorted(u for u, (d, _) in _UNITS.items() if d == dim and u)
        raise ValueError(f"quantity {quantity!r} has units {units!r}; allowed: {', '.join(allowed)}")
    return _STORED_UNITS[dim], _UNITS[key][1]


def _num(x) -> float:
    if x is None:
        return float("nan")
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"not a number: {x!r}") from None
    return v


def _text(x) -> str:
    return "" if x is None or (isinstance(x, float) and np.isnan(x)) else str(x)


class _Entry(dict):
    """mean, sd, n (+ attrs) of one quantity in stored units."""


def _from_summary(S: Summary, factor: float = 1.0) -> _Entry:
    return _Entry(mean=S.mean * factor, sd=S.sd * abs(factor), n=S.n)


def observations_from_table(table: pd.DataFrame, *, source: str = "user table") -> xr.Dataset:
    """Build the observation Dataset from a long table (see :func:`observations_from_csv`)."""
    df = table.copy()
    df.columns = [str(c).strip().lower() for c in df.columns]
    if "quantity" not in df.columns:
        raise ValueError(f"CSV needs a 'quantity' column; got columns {list(df.columns)}")
    if "value" not in df.columns and "mean" not in df.columns:
        raise ValueError("CSV needs a 'value' column (raw replicates) or a 'mean' column (summaries), or both")
    for col in ("value", "mean", "sd", "n", "units", "source", "note", "replicate"):
        if col not in df.columns:
            df[col] = np.nan
    df["quantity"] = df["quantity"].astype(str).str.strip()
    unknown = sorted(set(df["quantity"]) - set(QUANTITIES))
    if unknown:
        raise ValueError(f"unknown quantity {unknown[0]!r}; allowed: {', '.join(QUANTITIES)}")

    raw: dict[str, np.ndarray] = {}
    summary: dict[str, _Entry] = {}
    meta: dict[str, dict] = {}
    for q, rows in df.groupby("quantity", sort=False):
        units = rows["units"].dropna().astype(str).str.strip().unique()
        if len(units) > 1:
            raise ValueError(f"quantity {q!r} has mixed units {list(units)}")
        stored, factor = _unit(q, units[0] if len(units) else None)
        meta[q] = dict(units=stored, source="; ".join(sorted({_text(s) for s in rows["source"]} - {""})) or source,
                       note="; ".join(dict.fromkeys(t for t in map(_text, rows["note"]) if t)))
        has_value = rows["value"].notna()
        has_mean = rows["mean"].notna()
        if (has_value & has_mean).any():
            raise ValueError(f"quantity {q!r}: a row has both 'value' and 'mean'; use one per row")
        if has_value.any() and has_mean.any():
            raise ValueError(f"quantity {q!r}: give either raw values or a summary row, not both")
        if has_mean.sum() > 1:
            raise ValueError(f"quantity {q!r}: more than one summary row")
        if not (has_value.any() or has_mean.any()):
            raise ValueError(f"quantity {q!r}: no value or mean given")
        if has_value.any():
            vals = rows.loc[has_value]
            if vals["replicate"].notna().all():
                vals = vals.sort_values("replicate", kind="stable")
            raw[q] = np.array([_num(v) for v in vals["value"]]) * factor
        else:
            row = rows.loc[has_mean].iloc[0]
            n = _num(row["n"])
            if np.isfinite(n) and (n < 1 or n != int(n)):
                raise ValueError(f"quantity {q!r}: n must be a positive integer, got {row['n']!r}")
            sd = _num(row["sd"])
            if np.isfinite(sd) and sd < 0:
                raise ValueError(f"quantity {q!r}: sd must be >= 0, got {sd!r}")
            summary[q] = _Entry(mean=_num(row["mean"]) * factor, sd=sd * factor,
                                n=int(n) if np.isfinite(n) else 0)

    entries: dict[str, _Entry] = {}
    for q in _OUTPUTS:
        inputs, eq = _RAW_INPUTS.get(q, ((), ""))
        have_inputs = [i for i in inputs if i in raw or i in summary]
        direct = q in raw or q in summary
        if direct and have_inputs:
            raise ValueError(f"give either {q!r} or its raw inputs {list(inputs)}, not both")
        if q in raw:
            S = summarize(raw[q])
            entries[q] = _Entry(_from_summary(S), method="replicates", **meta[q])
        elif q in summary:
            entries[q] = _Entry(summary[q], method="reported summary", **meta[q])
        elif have_inputs:
            missing = [i for i in inputs if i not in raw]
            if missing:
                raise ValueError(f"{q} needs raw replicate values of {list(inputs)}; missing or summary-only: "
                                 f"{missing}")
            S = _from_raw(q, [raw[i] for i in inputs])
            src = "; ".join(dict.fromkeys(meta[i]["source"] for i in inputs))
            note = "; ".join(dict.fromkeys(meta[i]["note"] for i in inputs if meta[i]["note"]))
            entries[q] = _Entry(_from_summary(S), method=f"from replicates, {eq}", units=_STORED_UNITS[
                QUANTITIES[q][0]], source=src, note=note)
    _derive(entries, source)
    return _to_dataset(entries, source)


def _from_raw(q: str, arrays: list[np.ndarray]) -> Summary:
    if q in ("friction_pw", "friction_pp"):
        return friction_from_tilt(arrays[0])
    if q == "moisture_content":
        return moisture_content_dry_basis(*arrays)
    if q == "poisson_ratio":
        return poisson_ratio(*arrays)
    if q == "youngs_modulus":
        return elastic_modulus(*arrays)
    raise KeyError(q)  # pragma: no cover


def _derive(entries: dict[str, _Entry], source: str) -> None:
    """Shear modulus (if not given), seed mass, volume and equivalent diameter."""
    if "shear_modulus" not in entries and {"youngs_modulus", "poisson_ratio"} <= set(entries):
        E, nu = entries["youngs_modulus"], entries["poisson_ratio"]
        G = shear_modulus(E["mean"], nu["mean"]).mean
        # first-order propagation of the single-measurement spreads of E and nu
        sd = float(np.hypot(E["sd"] / (2 * (1 + nu["mean"])), E["mean"] * nu["sd"] / (2 * (1 + nu["mean"]) ** 2)))
        entries["shear_modulus"] = _Entry(mean=G, sd=sd, n=min(E["n"], nu["n"]), units="Pa", source=source,
                                          method="derived, Eq. 4: G = E / (2 (1 + nu)) from the means;"
                                                 " sd by first-order propagation", note="")
    if "thousand_grain_weight" in entries:
        T = entries["thousand_grain_weight"]
        m = seed_mass(T["mean"] * 1e3).mean  # kg -> g for the function
        entries["seed_mass"] = _Entry(mean=m, sd=T["sd"] / 1000.0, n=T["n"], units="kg", source=source,
                                      method="derived: thousand_grain_weight / 1000", note="")
        if "density" in entries:
            rho = entries["density"]
            V = seed_volume(m, rho["mean"]).mean
            rel = np.hypot(entries["seed_mass"]["sd"] / m, rho["sd"] / rho["mean"])
            entries["seed_volume"] = _Entry(mean=V, sd=V * rel, n=min(T["n"], rho["n"]), units="m3",
                                            source=source, method="derived: seed_mass / density;"
                                            " sd by first-order propagation", note="")
            d = equivalent_sphere_diameter(V).mean
            entries["seed_equivalent_diameter"] = _Entry(mean=d, sd=d * rel / 3.0, n=min(T["n"], rho["n"]),
                                                         units="m", source=source,
                                                         method="derived: (6 V / pi)^(1/3)", note="")


def _to_dataset(entries: dict[str, _Entry], source: str) -> xr.Dataset:
    data_vars = {}
    for q, e in entries.items():
        units = e["units"]
        long_name = QUANTITIES[q][1] if q in QUANTITIES else _DERIVED_LONG[q]
        base = dict(units=units, long_name=long_name, source=e.get("source", source), method=e.get("method", ""))
        if e.get("note"):
            base["note"] = e["note"]
        n = int(e["n"])
        sd = float(e["sd"])
        se = sd / np.sqrt(n) if n > 0 and np.isfinite(sd) else float("nan")
        name = "repose_angle_mean" if q == "repose_angle" else q
        stem = "repose_angle" if q == "repose_angle" else q
        data_vars[name] = xr.Variable((), float(e["mean"]), attrs=dict(base, statistic="mean"))
        sd_attrs = dict(base, statistic="sample standard deviation of single measurements (ddof=1)")
        if not np.isfinite(sd):
            sd_attrs["note"] = "not reported by the source: NaN; supply your own"
        data_vars[f"{stem}_sd"] = xr.Variable((), sd, attrs=sd_attrs)
        data_vars[f"{stem}_se"] = xr.Variable((), se, attrs=dict(base, statistic="standard error of the mean"))
        data_vars[f"{stem}_n"] = xr.Variable((), np.int64(n), attrs=dict(
            long_name=f"number of repetitions of {long_name}", units="1", source=base["source"],
            note="0 means unknown"))
    ds = xr.Dataset(data_vars)
    ds.attrs.update(
        title="Observed seed properties and repose angle for DEM calibration",
        source=source,
        conventions="scalars in SI units except angles (degree); *_sd: sd of single measurements, "
                    "*_se: standard error of the mean, *_n: repetitions (0 unknown)",
        created_by="jaxdem-calibration inference.observations",
    )
    return ds


def observations_from_csv(path) -> xr.Dataset:
    """Build the observation Dataset from a CSV file.

    Long format, one row per replicate measurement or per summary; lines
    starting with ``#`` are comments. Columns: ``quantity`` (see
    :data:`QUANTITIES`), ``units`` (e.g. deg, 1, %, g, mm, MPa, kg/m^3) and
    either ``value`` (one replicate; paired raw inputs such as wet/dry mass are
    paired by the optional ``replicate`` column, else by order) or ``mean``
    with optional ``sd`` and ``n``; optional ``source`` and ``note``.
    Raw inputs are turned into properties with Eq. 1-5 of Tao et al. (2023).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"observations CSV not found: {path}")
    try:
        table = pd.read_csv(path, comment="#", skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read CSV: {exc}") from None
    try:
        ds = observations_from_table(table, source=str(path.name))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    ds.attrs["csv_file"] = str(path)
    ds.attrs["csv_sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    return ds


def paper_observations(*, repose_angle_sd: float | None = None) -> xr.Dataset:
    """The measurements reported by Tao et al. (2023), as an observation Dataset.

    Built from the shipped ``data/tao2023_observations.csv`` with
    :func:`observations_from_csv`. The paper reports no standard deviations:
    ``repose_angle_sd`` (and every ``*_sd``) is NaN unless you pass
    ``repose_angle_sd`` (deg, > 0), recorded as user-provided in attrs.
    """
    with resources.as_file(resources.files("inference.observations") / "data" / PAPER_CSV) as csv:
        ds = observations_from_csv(csv)
    ds.attrs["source"] = PAPER_REFERENCE
    ds.attrs["csv_file"] = f"inference/observations/data/{PAPER_CSV}"
    for name in ds.data_vars:
        if ds[name].attrs.get("source", "").startswith("Tao et al. 2023"):
            ds[name].attrs["reference"] = PAPER_REFERENCE
    if repose_angle_sd is not None:
        ds = with_repose_angle(ds, mean=float(ds["repose_angle_mean"]), sd=repose_angle_sd,
                               n=int(ds["repose_angle_n"]), source=ds["repose_angle_mean"].attrs["source"],
                               note="mean and n from the paper; sd provided by the user")
    return ds


def with_repose_angle(ds: xr.Dataset, angles=None, *, mean: float | None = None, sd: float | None = None,
                      n: int | None = None, source: str = "user", note: str = "") -> xr.Dataset:
    """Copy of ``ds`` with the repose-angle statistics replaced.

    Either ``angles`` (deg, one per photo or replicate: mean, sd and n are computed)
    or ``mean`` with ``sd`` and ``n``.
    """
    if angles is not None:
        if mean is not None or sd is not None or n is not None:
            raise ValueError("give either angles or mean/sd/n, not both")
        S = summarize(angles, units="degree")
        mean, sd, n = S.mean, S.sd, S.n
        method = "replicates"
    else:
        if mean is None or n is None:
            raise ValueError("with_repose_angle needs angles, or mean and n (and sd)")
        method = "given summary"
    if not (np.isfinite(mean) and 0 < mean < 90):
        raise ValueError(f"repose angle mean must be in (0, 90) deg, got {mean!r}")
    sd = float("nan") if sd is None else float(sd)
    if np.isfinite(sd) and sd <= 0:
        raise ValueError(f"repose_angle_sd must be > 0 deg, got {sd!r}")
    if int(n) < 1:
        raise ValueError(f"repose_angle_n must be >= 1, got {n!r}")
    out = ds.copy()
    attrs = dict(units="degree", long_name=QUANTITIES["repose_angle"][1], source=source, method=method)
    if note:
        attrs["note"] = note
    se = sd / np.sqrt(int(n)) if np.isfinite(sd) else float("nan")
    out["repose_angle_mean"] = xr.Variable((), float(mean), attrs=dict(attrs, statistic="mean"))
    out["repose_angle_sd"] = xr.Variable((), sd, attrs=dict(
        attrs, statistic="sample standard deviation of single measurements (ddof=1)"))
    out["repose_angle_se"] = xr.Variable((), se, attrs=dict(attrs, statistic="standard error of the mean"))
    out["repose_angle_n"] = xr.Variable((), np.int64(n), attrs=dict(
        long_name="number of repetitions of the repose angle", units="1", source=source))
    return out


def observations_table(ds: xr.Dataset) -> pd.DataFrame:
    """One row per quantity: mean, sd, se, n, units (for printing)."""
    rows = []
    for name in ds.data_vars:
        if name.endswith(("_sd", "_se", "_n")):
            continue
        stem = "repose_angle" if name == "repose_angle_mean" else name
        rows.append(dict(quantity=stem, mean=float(ds[name]), sd=float(ds[f"{stem}_sd"]),
                         se=float(ds[f"{stem}_se"]), n=int(ds[f"{stem}_n"]),
                         units=ds[name].attrs.get("units", ""), method=ds[name].attrs.get("method", "")))
    return pd.DataFrame(rows).set_index("quantity")
