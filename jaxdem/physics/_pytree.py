"""Small helpers: frozen dataclasses registered as JAX pytrees, per-field base dimensions (batching by
field name), concreteness checks."""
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
    """A static (hashable, not traced) dataclass field."""
    return dataclasses.field(metadata={"static": True}, **kw)


def batched(ndim: int, **kw):
    """A pytree field whose leaves have ``ndim`` dimensions per copy (0: a scalar per copy, 1: a vector,
    ...); a leaf with one dimension more carries a leading batch axis. For a dict field the number
    applies to every value. :func:`leaf_ndims` reads it by field name."""
    return dataclasses.field(metadata={"ndim": int(ndim)}, **kw)


def leaf_ndims(tree) -> list:
    """The per-copy number of dimensions of every leaf of ``tree`` (in ``jax.tree.leaves`` order), read
    from the :func:`batched` declaration of the nearest enclosing dataclass field along the leaf's path
    (by field NAME, so adding or reordering fields cannot shift them). Raises TypeError for a leaf
    without a declaration."""
    out = []
    for path, _ in jax.tree_util.tree_flatten_with_path(tree)[0]:
        node, nd = tree, None
        for key in path:
            if isinstance(key, jax.tree_util.GetAttrKey):
                field = {f.name: f for f in dataclasses.fields(node)}[key.name]
                nd = field.metadata.get("ndim", nd)
                node = getattr(node, key.name)
            elif isinstance(key, jax.tree_util.DictKey):
                node = node[key.key]
            elif isinstance(key, jax.tree_util.SequenceKey):
                node = node[key.idx]
        if nd is None:
            raise TypeError(f"leaf {jax.tree_util.keystr(path)} has no batched(ndim) declaration")
        out.append(nd)
    return out


def is_concrete(x) -> bool:
    """True when ``x`` is a plain number/array we can inspect (not a tracer or placeholder)."""
    if isinstance(x, (int, float, np.ndarray, np.generic)):
        return True
    if isinstance(x, jax.Array):
        return not isinstance(x, jax.core.Tracer)
    return False


def as_numpy(x) -> np.ndarray:
    """``x`` on the host as a float64 numpy array."""
    return np.asarray(jax.device_get(x), dtype=float)
