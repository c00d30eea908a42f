"""Persistent XLA compilation cache: a compiled simulation is reused by later processes.

A ``Config`` compiles its chunk program once per process (3-10 s on a 2-core CPU, about as long as a
``tiny`` run, and 10-20 % of a ``reduced`` batch).  With the cache on, the next ``demcal simulate``,
a Dask worker or a resumed campaign loads it from disk instead (measured: ``tiny`` run 15.5 -> 9.8 s
in a fresh process).  The cache is JAX's own (``jax_compilation_cache_dir``); entries are keyed by
the program, the JAX version and the device, so a stale entry is never used.

Location: ``$JAXDEM_COMPILATION_CACHE`` if set (``off``, ``0`` or empty turns the cache off), else
``~/.cache/jaxdem/xla``.
"""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ["enable_compilation_cache", "default_cache_dir"]

_OFF = {"", "0", "off", "false", "no", "none"}


def default_cache_dir() -> str | None:
    """The cache folder from ``$JAXDEM_COMPILATION_CACHE`` (None when turned off) or the default."""
    env = os.environ.get("JAXDEM_COMPILATION_CACHE")
    if env is not None:
        return None if env.strip().lower() in _OFF else env
    return str(Path.home() / ".cache" / "jaxdem" / "xla")


def enable_compilation_cache(path: str | os.PathLike | None = None, min_compile_seconds: float = 1.0) -> str | None:
    """Turn JAX's persistent compilation cache on in ``path`` (default :func:`default_cache_dir`) for
    programs that took at least ``min_compile_seconds`` to compile; returns the folder (None: off).
    A folder that cannot be created leaves the cache off (compiling is then only slower)."""
    import jax

    folder = default_cache_dir() if path is None else str(path)
    if folder is None:
        return None
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_seconds))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
