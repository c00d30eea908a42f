"""Concurrent benchmark processes, each pinned to its own share of the cores with a single-threaded XLA.

Used by ``lifted_cylinder.py`` and ``lifted_cylinder_liggghts.py`` ("N processes" modes).  The Dask
workers of :mod:`jaxdem.campaigns.dask` are pinned too but keep XLA's threading flags untouched (their
stores must equal a one-process store bit for bit); these benchmark processes need not.
"""
from __future__ import annotations

import os

#: XLA flags of a single-threaded CPU process (appended to any XLA_FLAGS already set)
SINGLE_THREAD_XLA = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def usable_cores() -> list[int]:
    return sorted(os.sched_getaffinity(0))


def core_share(k: int, n_proc: int, cores: list[int] | None = None) -> list[int]:
    """The cores of process ``k`` of ``n_proc``: consecutive equal shares (all cores if fewer than n_proc)."""
    cores = usable_cores() if cores is None else list(cores)
    per = max(len(cores) // int(n_proc), 1)
    return cores[k * per:(k + 1) * per] or cores


def single_thread_env(base: dict | None = None) -> dict:
    """``base`` (default: this process's environment) with a single-threaded XLA and one OpenMP/BLAS thread."""
    env = dict(os.environ if base is None else base)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + SINGLE_THREAD_XLA).strip()
    env["OMP_NUM_THREADS"] = env["OPENBLAS_NUM_THREADS"] = env["MKL_NUM_THREADS"] = "1"
    return env
