"""The native CPU kernel of the sphere-sphere contacts (``Config.force_kernel = "native"``).

XLA's CPU code for the vectorised contact pipeline costs ~0.3 us per near pair (``docs/jaxdem.md``); the same
pipeline as one scalar C++ loop (``pair_forces.cc``: hertz normal, ``mindlin`` or ``none`` tangential, every
built-in rolling model), called as an XLA FFI custom call, replaces the blocked loop of
:func:`jaxdem.physics.forces.compute_forces` over the near pairs. With it the two list builds of a step run
native too (``lists.cc``): the Verlet half list (:func:`verlet_pairs`, the same sorted list as
:func:`jaxdem.physics.neighbors.build_pairs`), the near-contact compaction (:func:`near_list`, as
:func:`jaxdem.physics.neighbors.contact_list` and the history gather of a refresh) and the compaction of the wall
lists (:func:`wall_lists`). The wall contacts and their geometry, the history remap and the integration stay in
JAX; on an accelerator the JAX path is the only one.

The library is compiled on first use with the machine's C++ compiler (``$CXX`` or ``c++``) against the FFI
headers that jaxlib ships, into ``$JAXDEM_NATIVE_CACHE`` (default ``~/.cache/jaxdem/native``), named by a hash of
the source, the headers, the flags and the compiler, and written atomically (concurrent processes may build
it at once). The flags keep IEEE arithmetic of the table's dtype: no fast-math, no multiply-add contraction
(``-ffp-contract=off``) and no ``-march``, so the same binary gives the same bits on any x86-64 CPU.

Only the models registered under their built-in names by :mod:`jaxdem.physics.contact` are native
(:data:`NATIVE_TANGENTIAL`, :data:`NATIVE_ROLLING`, :data:`NATIVE_NORMAL`); :func:`native_models` says None
for any other choice (a model registered from outside, or a built-in name replaced), and ``"auto"`` then
keeps the JAX kernel.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .. import contact

__all__ = ["SOURCE", "SOURCES", "FLAGS", "verlet_pairs", "near_list", "wall_lists",
           "NativeUnavailable", "library_path", "load", "available", "native_models",
           "pair_forces", "FORCE_KERNELS", "FORCE_KERNEL_ENV", "resolve_force_kernel", "env_force_kernel"]

SOURCE = Path(__file__).with_name("pair_forces.cc")
#: every source compiled into the one library (the contact kernel and the list builds)
SOURCES = (SOURCE, Path(__file__).with_name("lists.cc"))
#: compiler flags: optimised, IEEE arithmetic (no fast-math, no FMA contraction, no -march)
FLAGS = ("-O2", "-std=c++17", "-shared", "-fPIC", "-fno-math-errno", "-ffp-contract=off")
#: ``Config.force_kernel`` values: the JAX kernel, the native one, or native where it can run (CPU, built-in models)
FORCE_KERNELS = ("xla", "native", "auto")
#: the environment variable that sets ``Simulation.create``'s default force kernel (default 'auto')
FORCE_KERNEL_ENV = "JAXDEM_FORCE_KERNEL"
_TARGETS = {"float32": "jaxdem_pair_forces_f32", "float64": "jaxdem_pair_forces_f64"}
#: FFI target -> library symbol of every handler (pair forces, Verlet pairs, near list; per dtype)
_HANDLERS = {f"jaxdem_{kind}_{suffix}": f"Jaxdem{Kind}{suffix.upper()}"
             for kind, Kind in (("pair_forces", "PairForces"), ("verlet_pairs", "VerletPairs"),
                                ("near_list", "NearList"))
             for suffix in ("f32", "f64")}
_HANDLERS["jaxdem_wall_lists"] = "JaxdemWallLists"
_SUFFIX = {"float32": "f32", "float64": "f64"}
#: native codes of the built-in models (the registry entry must be the one registered under that name)
NATIVE_NORMAL = {"hertz": 0}
NATIVE_TANGENTIAL = {"mindlin": 0, "none": 1}
NATIVE_ROLLING = {"none": 0, "edem": 1, "cdt": 2, "epsd": 3, "epsd2": 4, "cdt_notorsion": 5, "edem_sphere": 6}
_BUILTIN = {
    "normal": {"hertz": contact.normal.hertz},
    "tangential": {"mindlin": contact.tangential.mindlin, "none": contact.tangential.none},
    "rolling": {name: getattr(contact.rolling, name) for name in NATIVE_ROLLING},
}
_lock = threading.Lock()
_loaded: dict = {}


class NativeUnavailable(RuntimeError):
    """The native kernel cannot be built or loaded here (no compiler, no FFI headers, no CPU backend)."""


def _compiler() -> str:
    cxx = os.environ.get("CXX") or shutil.which("c++") or shutil.which("g++")
    if not cxx:
        raise NativeUnavailable("no C++ compiler (set CXX or install g++) for the native contact kernel")
    return cxx


def _include_dir() -> Path:
    try:
        inc = Path(jax.ffi.include_dir())
    except AttributeError as e:  # jax < 0.4.38
        raise NativeUnavailable(f"this jax ({jax.__version__}) has no jax.ffi.include_dir") from e
    if not (inc / "xla" / "ffi" / "api" / "ffi.h").exists():
        raise NativeUnavailable(f"the XLA FFI headers are missing under {inc}")
    return inc


def _cache_dir() -> Path:
    env = os.environ.get("JAXDEM_NATIVE_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "jaxdem" / "native"


def library_path() -> Path:
    """Where the library for this source, these headers, flags and compiler lives (built or not)."""
    cxx, inc = _compiler(), _include_dir()
    h = hashlib.sha256(b"".join(src.read_bytes() for src in SOURCES))
    for f in sorted((inc / "xla" / "ffi" / "api").glob("*.h")):
        h.update(f.read_bytes())
    h.update(" ".join(FLAGS).encode())
    try:
        h.update(subprocess.run([cxx, "--version"], capture_output=True, text=True, check=True).stdout.encode())
    except (OSError, subprocess.CalledProcessError) as e:
        raise NativeUnavailable(f"the C++ compiler {cxx!r} does not run: {e}") from e
    return _cache_dir() / f"pair_forces-{h.hexdigest()[:16]}.so"


def _build(path: Path) -> None:
    """Compile SOURCE into ``path`` (written under a temporary name, then renamed: atomic)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so.tmp", dir=path.parent)
    os.close(fd)
    cmd = [_compiler(), *FLAGS, f"-I{_include_dir()}", *map(str, SOURCES), "-o", tmp]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode:
        os.unlink(tmp)
        raise NativeUnavailable("building the native contact kernel failed:\n" + " ".join(cmd) + "\n"
                                + r.stderr[-2000:])
    os.replace(tmp, path)


def load() -> Path:
    """Build (once per machine) and register (once per process) the native kernel; returns the library path.
    Raises :class:`NativeUnavailable` where it cannot."""
    with _lock:
        if "path" in _loaded:
            return _loaded["path"]
        path = library_path()
        if not path.exists():
            _build(path)
        lib = ctypes.cdll.LoadLibrary(str(path))
        for target, symbol in _HANDLERS.items():
            jax.ffi.register_ffi_target(target, jax.ffi.pycapsule(getattr(lib, symbol)), platform="cpu")
        _loaded["path"], _loaded["lib"] = path, lib
        return path


def available() -> bool:
    """True where the native kernel builds and loads (and JAX runs on the CPU)."""
    if jax.default_backend() != "cpu":
        return False
    try:
        load()
    except NativeUnavailable:
        return False
    return True


def native_models(cfg):
    """(tangential code, rolling code) of ``cfg``'s models, or None where one of them has no native form."""
    chosen = {"normal": (cfg.normal_model, contact.NORMAL_REGISTRY, NATIVE_NORMAL),
              "tangential": (cfg.tangential_model, contact.TANGENTIAL_REGISTRY, NATIVE_TANGENTIAL),
              "rolling": (cfg.rolling_model, contact.ROLLING_REGISTRY, NATIVE_ROLLING)}
    for aspect, (name, registry, codes) in chosen.items():
        entry = registry.get(name)
        if name not in codes or entry is None or entry.parameters or entry[0] is not _BUILTIN[aspect][name]:
            return None
    return NATIVE_TANGENTIAL[cfg.tangential_model], NATIVE_ROLLING[cfg.rolling_model]


def env_force_kernel() -> str:
    """The kernel ``$JAXDEM_FORCE_KERNEL`` asks for (``"auto"`` where unset or empty); a value outside
    :data:`FORCE_KERNELS` is a ValueError naming the variable, its value and the allowed ones."""
    value = os.environ.get(FORCE_KERNEL_ENV, "").strip() or "auto"
    if value not in FORCE_KERNELS:
        raise ValueError(f"${FORCE_KERNEL_ENV}={value!r} is out of range: allowed one of {', '.join(FORCE_KERNELS)} "
                         "(or unset it)")
    return value


def resolve_force_kernel(cfg_kernel: str, cfg) -> str:
    """The kernel a ``Config`` runs: ``"xla"`` or ``"native"``. ``"auto"`` is native where the JAX backend is the
    CPU, the models are native (:func:`native_models`) and the library builds; ``"native"`` where that is not so
    raises ValueError / :class:`NativeUnavailable` with the reason."""
    if cfg_kernel not in FORCE_KERNELS:
        raise ValueError(f"force_kernel={cfg_kernel!r} is not one of {FORCE_KERNELS}")
    if cfg_kernel == "xla":
        return "xla"
    models_ok = native_models(cfg) is not None
    if cfg_kernel == "auto":
        return "native" if models_ok and available() else "xla"
    if not models_ok:
        raise ValueError(f"force_kernel='native' has no native form of the models normal={cfg.normal_model!r}, "
                         f"tangential={cfg.tangential_model!r}, rolling={cfg.rolling_model!r} (native: "
                         f"{tuple(NATIVE_NORMAL)}, {tuple(NATIVE_TANGENTIAL)}, {tuple(NATIVE_ROLLING)}); use 'xla'")
    if jax.default_backend() != "cpu":
        raise NativeUnavailable(f"force_kernel='native' runs on the CPU only (JAX backend: {jax.default_backend()})")
    load()
    return "native"


def pair_forces(cfg, table, ci, cj, n_c, hist_t, hist_r, p: contact.Interaction, dt, n_bodies: int):
    """The native kernel on the first ``n_c`` pairs (ci, cj) (P,) of one copy (no batch axis; under ``vmap`` it
    runs copy after copy).

    ``table`` (S, 15) the packed sphere table; hist_t, hist_r (P, 3); ``p`` the seed-seed :class:`Interaction`;
    dt (s). Returns (ft (n_bodies, 6) force | torque per body, hist_t, hist_r (P, 3), zero where not touching).
    """
    load()
    codes = native_models(cfg)
    if codes is None:
        raise ValueError("the configured contact models have no native form (jaxdem.physics.native.native_models)")
    dtype = table.dtype
    target = _TARGETS[jnp.dtype(dtype).name]
    params = jnp.stack([jnp.asarray(v, dtype) for v in (p.youngs_modulus, p.shear_modulus, p.beta, p.friction,
                                                         p.rolling_friction, dt, cfg.rolling_omega_reg)])
    P = ci.shape[0]
    out = (jax.ShapeDtypeStruct((n_bodies, 6), dtype), jax.ShapeDtypeStruct((P, 3), dtype),
           jax.ShapeDtypeStruct((P, 3), dtype))
    call = jax.ffi.ffi_call(target, out, vmap_method="sequential", input_output_aliases={4: 1, 5: 2})
    return call(table, ci.astype(jnp.int32), cj.astype(jnp.int32), jnp.asarray(n_c, jnp.int32), hist_t, hist_r,
                params, tangential=np.int32(codes[0]), rolling=np.int32(codes[1]),
                limit_normal_force=np.int32(bool(cfg.limit_normal_force)))


def verlet_pairs(x, radius, body, skin, capacity: int):
    """The Verlet half list of one copy by the native search (no batch axis; under ``vmap`` copy after copy):
    (i, j (capacity,) int32 sorted by key i * S + j, padding 0; n_pairs () int32, the true number).

    The pairs i < j of different ``body`` (S,) with |x_j - x_i| < (r_i + skin/2) + (r_j + skin/2) in the dtype
    of x (S, 3) m: the list :func:`jaxdem.physics.neighbors.build_pairs` builds, found through a cell grid of
    its own (no cell capacity, so nothing but the pair capacity can overflow)."""
    load()
    dtype = x.dtype
    target = f"jaxdem_verlet_pairs_{_SUFFIX[jnp.dtype(dtype).name]}"
    out = (jax.ShapeDtypeStruct((capacity,), jnp.int32), jax.ShapeDtypeStruct((capacity,), jnp.int32),
           jax.ShapeDtypeStruct((), jnp.int32))
    call = jax.ffi.ffi_call(target, out, vmap_method="sequential")
    return call(x, radius.astype(dtype), body.astype(jnp.int32), jnp.asarray([skin], dtype))


def near_list(x, radius, i, j, n_pairs, hist_t, hist_r, contact_skin, length: int):
    """The near-contact list of one copy by the native compaction: (c, ci, cj (length,) int32, n_c () int32,
    hist_t, hist_r (length, 3)): the Verlet slots k < n_pairs of (i, j) (P,) closer than r_i + r_j +
    ``contact_skin`` in slot order (padding c = P, ci = cj = 0), their spheres, and their Verlet-ordered
    histories (P, 3) gathered (zero in the padding): :func:`jaxdem.physics.neighbors.contact_list` and the
    gathers of ``step._select_near``, entry for entry."""
    load()
    dtype = x.dtype
    target = f"jaxdem_near_list_{_SUFFIX[jnp.dtype(dtype).name]}"
    ints = jax.ShapeDtypeStruct((length,), jnp.int32)
    out = (ints, ints, ints, jax.ShapeDtypeStruct((), jnp.int32), jax.ShapeDtypeStruct((length, 3), hist_t.dtype),
           jax.ShapeDtypeStruct((length, 3), hist_r.dtype))
    call = jax.ffi.ffi_call(target, out, vmap_method="sequential")
    return call(x, radius.astype(dtype), i.astype(jnp.int32), j.astype(jnp.int32), jnp.asarray(n_pairs, jnp.int32),
                hist_t, hist_r, jnp.asarray([contact_skin], dtype))


def wall_lists(cand, capacity: int):
    """Each wall's candidates ``cand`` (W, S) bool compacted by the native loop: (idx (W, capacity) int32, ascending
    sphere indices, padding S; n (W,) int32 the true numbers; in_list (W, S) bool, the candidates that found a
    slot): the compaction of :func:`jaxdem.physics.neighbors.build_wall_lists`, entry for entry."""
    load()
    W, S = cand.shape
    out = (jax.ShapeDtypeStruct((W, capacity), jnp.int32), jax.ShapeDtypeStruct((W,), jnp.int32),
           jax.ShapeDtypeStruct((W, S), jnp.bool_))
    return jax.ffi.ffi_call("jaxdem_wall_lists", out, vmap_method="sequential")(cand.astype(jnp.bool_))
