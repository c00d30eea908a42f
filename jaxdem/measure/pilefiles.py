"""Piles from other DEM codes: sphere centres and radii from a LIGGGHTS dump or a CSV (EDEM export).

* LIGGGHTS/LAMMPS text dump (``dump ... custom ... id type radius x y z``): the LAST snapshot of the
  file; the ``ITEM: ATOMS`` header names the columns (any order, extra columns ignored; ``x y z`` or
  ``xs ys zs`` are not accepted: scaled coordinates need the box), ``radius`` or ``diameter`` required.
* CSV with a header: columns ``x``, ``y``, ``z`` and ``radius`` (or ``diameter``); case, spaces and a
  ``position`` prefix are ignored; ``#`` comment lines are allowed.  A unit in brackets after the name
  (``Position X [mm]``, ``Radius (m)``) is read and the column converted to metres (:data:`LENGTH_UNITS`:
  m, cm, mm, um; another unit is refused naming it); a column without a unit is in metres.
  ``length_scale`` (e.g. 1e-3 for mm) is for files without units: with a unit in the header it is
  refused, as it would convert twice.

Both return ``(positions (N, 3), radii (N,))`` and raise ``ValueError`` naming the file and what is wrong.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

__all__ = ["read_liggghts_dump", "read_pile_csv", "read_pile", "PILE_FORMATS", "LENGTH_UNITS"]

PILE_FORMATS = ("liggghts", "csv")

#: length units a CSV header may give (``Position X [mm]``) and their factor to metres
LENGTH_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "\u00b5m": 1e-6, "\u03bcm": 1e-6}


def _check(path, pos, rad):
    if pos.shape[0] == 0:
        raise ValueError(f"{path}: no spheres in the file")
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(rad))):
        raise ValueError(f"{path}: non-finite coordinates or radii")
    if np.any(rad <= 0):
        raise ValueError(f"{path}: radii must be > 0, got {float(rad.min())!r}")
    return pos, rad


def _last_snapshot(lines, path):
    starts = [i for i, ln in enumerate(lines) if ln.startswith("ITEM: ATOMS")]
    if not starts:
        raise ValueError(f"{path}: not a LIGGGHTS dump (no 'ITEM: ATOMS' line)")
    i = starts[-1]
    n = None
    for j in range(i - 1, -1, -1):
        if lines[j].startswith("ITEM: NUMBER OF ATOMS"):
            try:
                n = int(lines[j + 1].split()[0])
            except (IndexError, ValueError):
                raise ValueError(f"{path}: bad 'ITEM: NUMBER OF ATOMS' line") from None
            break
    if n is None:
        raise ValueError(f"{path}: no 'ITEM: NUMBER OF ATOMS' before the last 'ITEM: ATOMS'")
    return lines[i].split()[2:], lines[i + 1:i + 1 + n], n


def read_dump_table(path):
    """``(columns, rows (n, k))`` of the last snapshot of a LIGGGHTS/LAMMPS text ``dump custom`` file."""
    try:
        lines = Path(path).read_text().splitlines()
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file (a LIGGGHTS text dump is expected)") from None
    cols, rows, n = _last_snapshot(lines, path)
    if len(rows) < n:
        raise ValueError(f"{path}: the last snapshot is cut short ({len(rows)} of {n} atoms)")
    try:
        a = np.array([[float(v) for v in r.split()] for r in rows]).reshape(n, -1)
    except ValueError:
        raise ValueError(f"{path}: non-numeric values in the atom rows, or not {len(cols)} columns {cols}") from None
    if a.shape[1] != len(cols):
        raise ValueError(f"{path}: atom rows do not have the {len(cols)} columns {cols}")
    return cols, a


def read_liggghts_dump(path, length_scale: float = 1.0):
    """Sphere centres and radii (m) of the last snapshot of a LIGGGHTS text dump."""
    cols, a = read_dump_table(path)
    need = ["x", "y", "z"]
    if not set(need) <= set(cols) or not ({"radius", "diameter"} & set(cols)):
        raise ValueError(f"{path}: the dump needs columns x y z and radius (or diameter), has {cols}")
    pos = a[:, [cols.index(c) for c in need]] * length_scale
    rad = (a[:, cols.index("radius")] if "radius" in cols else 0.5 * a[:, cols.index("diameter")]) * length_scale
    return _check(path, pos, rad)


def _column_key(name: str) -> str:
    k = re.sub(r"[\[(].*?[\])]", "", str(name)).strip().lower()
    k = re.sub(r"^position[\s_:.-]*", "", k)
    return k.replace(" ", "")


def _column_unit(name: str):
    """The unit in brackets of a column name (``Position X [mm]`` -> ``"mm"``), or None."""
    m = re.search(r"[\[(]\s*([^\])]*?)\s*[\])]", str(name))
    return m.group(1) if m and m.group(1) else None


def _metres_per_unit(path, column: str, length_scale: float) -> float:
    """The factor that converts the values of a length ``column`` to metres (its unit, else ``length_scale``)."""
    unit = _column_unit(column)
    if unit is None:
        return length_scale
    factor = LENGTH_UNITS.get(unit.lower())
    if factor is None:
        raise ValueError(f"{path}: column {column!r}: unknown length unit {unit!r}; allowed: m, cm, mm, um "
                         "(no unit: m)")
    if length_scale != 1.0:
        raise ValueError(f"{path}: column {column!r} gives its unit ({unit}), so a length scale of {length_scale:g} "
                         "would convert twice: leave the length scale (--length-scale) out")
    return factor


def read_pile_csv(path, length_scale: float = 1.0):
    """Sphere centres and radii (m) from a CSV with x, y, z and radius (or diameter) columns, each
    converted to metres from the unit in its header (see the module docstring)."""
    import pandas as pd

    try:
        df = pd.read_csv(path, comment="#", skipinitialspace=True)
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text CSV file") from None
    except Exception as exc:  # pandas parser / empty-file errors
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"{path}: cannot read as CSV ({first})") from None
    keys = {_column_key(c): c for c in df.columns}
    if not {"x", "y", "z"} <= set(keys) or not ({"radius", "diameter", "r"} & set(keys)):
        raise ValueError(f"{path}: the CSV needs columns x, y, z and radius (or diameter), has {list(df.columns)}")
    rcol = keys.get("radius") or keys.get("r")
    cols = [keys["x"], keys["y"], keys["z"], rcol or keys["diameter"]]
    scale = np.array([_metres_per_unit(path, c, length_scale) for c in cols])
    try:
        a = df[cols].to_numpy(dtype=float) * scale
    except ValueError:
        raise ValueError(f"{path}: non-numeric values in the x, y, z or radius columns") from None
    return _check(path, a[:, :3], a[:, 3] if rcol else 0.5 * a[:, 3])


def read_pile(path, fmt: str | None = None, length_scale: float = 1.0):
    """Read a pile file; ``fmt`` ``liggghts`` or ``csv`` (default: ``csv`` for ``.csv`` files, else ``liggghts``)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"pile file not found: {path}")
    fmt = fmt or ("csv" if p.suffix.lower() == ".csv" else "liggghts")
    if fmt not in PILE_FORMATS:
        raise ValueError(f"format={fmt!r} is not known: allowed {PILE_FORMATS}")
    reader = read_pile_csv if fmt == "csv" else read_liggghts_dump
    return reader(p, length_scale=length_scale)
