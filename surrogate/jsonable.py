"""``jsonable(obj)``: numpy scalars/arrays to Python types and NaN/inf to None, recursively, so that
``json.dumps`` writes valid JSON (every ``--json`` of the ``demcal`` commands goes through it)."""
from __future__ import annotations

import numpy as np

__all__ = ["jsonable"]


def jsonable(obj):
    """Recursively convert numpy scalars/arrays to Python types and NaN/inf to None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [jsonable(v) for v in obj.tolist()]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if np.isfinite(v) else None
    if isinstance(obj, np.str_):
        return str(obj)
    return obj
