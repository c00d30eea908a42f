"""Small helpers: frozen dataclasses registered as JAX pytrees, concreteness checks."""
from __future__ import annotations

import dataclasses

import jax
import numpy as np


def pytree_dataclass(cls):
    """Make ``cls`` a frozen dataclass and register it as a pytree.

    Fields marked ``dataclasses.field(metadata={"static": True})`` are static (hashable metadata);
    all other fields are pytree children (arrays, traced under ``jit``/``vmap``).
    """
    cls = dataclasses.dataclass(frozen=True)(cls)
    data, meta = [], []
    for f in dataclasses.fields(cls):
        (meta if f.metadata.get("static", False) else data).append(f.name)
    jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)
    cls.replace = lambda self, **kw: dataclasses.replace(self, **kw)
    return cls


def static_field(**kw):
    return dataclasses.field(metadata={"static": True}, **kw)


def is_concrete(x) -> bool:
    """True when ``x`` is a plain number/array we can inspect (not a tracer or placeholder)."""
    if isinstance(x, (int, float, np.ndarray, np.generic)):
        return True
    if isinstance(x, jax.Array):
        return not isinstance(x, jax.core.Tracer)
    return False


def as_numpy(x) -> np.ndarray:
    return np.asarray(jax.device_get(x), dtype=float)
