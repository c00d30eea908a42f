"""Piles from other DEM codes: sphere centres and radii from a LIGGGHTS dump or a CSV (EDEM export).

* LIGGGHTS/LAMMPS text dump (``dump ... custom ... id type radius x y z``): the LAST snapshot of the
  file; the ``ITEM: ATOMS`` header names the columns (any order, extra columns ignored; ``x y z`` or
  ``xs ys zs`` are not accepted: scaled coordinates need the box), ``radius`` or ``diameter`` required.
* CSV with a header: columns ``x``, ``y``, ``z`` and ``radius`` (or ``diameter``); case, spaces, a
  ``position`` prefix and a unit suffix in brackets are ignored (``Position X [m]``, ``Radius (m)``);
  ``#`` comment lines are allowed.  Lengths in metres (``length_scale`` converts, e.g. 1e-3 for mm).

Both return ``(positions (N, 3), radii (N,))`` and raise ``ValueError`` naming the file and what is wrong.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

__all__ = ["read_liggghts_dump", "read_pile_csv", "read_pile", "PILE_FORMATS"]

PILE_FORMATS = ("liggghts", "csv")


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


def read_pile_csv(path, length_scale: float = 1.0):
    """Sphere centres and radii (m) from a CSV with x, y, z and radius (or diameter) columns."""
    import pandas as pd

    try:
        df = pd.read_csv(path, comment="#", skipinitialspace=True)
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text CSV file") from None
    except Exception as exc:  # pandas parser / empty-file errors
        raise ValueError(f"{path}: cannot read as CSV ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
    keys = {_column_key(c): c for c in df.columns}
    if not {"x", "y", "z"} <= set(keys) or not ({"radius", "diameter", "r"} & set(keys)):
        raise ValueError(f"{path}: the CSV needs columns x, y, z and radius (or diameter), has {list(df.columns)}")
    try:
        pos = df[[keys["x"], keys["y"], keys["z"]]].to_numpy(dtype=float) * length_scale
        rcol = keys.get("radius") or keys.get("r")
        rad = (df[rcol].to_numpy(dtype=float) if rcol else 0.5 * df[keys["diameter"]].to_numpy(dtype=float))
    except ValueError:
        raise ValueError(f"{path}: non-numeric values in the x, y, z or radius columns") from None
    return _check(path, pos, rad * length_scale)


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
