"""Benchmark: the lifted-cylinder repose test in jaxdem against its LIGGGHTS 3.8 twin (seconds per angle).

The scenario is a jaxdem preset (default ``reduced``: 250 nine-sphere green-onion seeds in a 12.3 mm
steel cylinder on a steel plate).  LIGGGHTS runs the same scenario, written by the library's LIGGGHTS engine
(:mod:`jaxdem.scenarios.lifted_cylinder.liggghts`, input
``jaxdem/scenarios/lifted_cylinder/liggghts/lifted_cylinder.in``; this script calls it and keeps its own layout
of piles, seeds and reports):

* seed: jaxdem's own template (``jaxdem.physics.shapes.green_onion_seed()``) written as a LIGGGHTS multisphere
  template (``fix particletemplate/multisphere``, mm, scaled), in NCLASSES equal-probability size classes
  of the preset's truncated-normal size factor (``particledistribution/discrete/numberbased``);
* geometry: the preset's cylinder diameter, an open mesh cylinder (ASCII STL written here) of the same
  height as jaxdem's (``col_height + 0.05``), steel plate = ``zplane`` primitive wall at z = 0;
* materials: seed density, E x ``stiffness_scale``, Poisson; steel = ``jaxdem.physics.materials.Material.steel()``;
  restitution, friction and rolling friction seed-seed and seed-steel of each parameter setting
  (defaults :data:`jaxdem.scenarios.lifted_cylinder.DEFAULTS`); Hertz-Mindlin with history, ``rolling_friction cdt``;
* time step ``jaxdem.scenarios.lifted_cylinder.time_step`` (the same dt in both codes), neighbour skin
  ``skin_fraction x`` the largest sphere radius;
* phases (``jaxdem.scenarios.lifted_cylinder.phase_protocol``): settle (at most ``settle_time``, stopped at rest),
  lift at
  ``lift_speed`` (``fix move/mesh ... linear 0 0 v`` from the end of the settle phase) until the bottom
  rim is ``lift_clearance`` above the top of the settled fill, rest (at most ``rest_time``, stopped at
  rest); at rest = kinetic energy (bodies, translational + rotational) below ``n m rest_speed^2 / 2``,
  checked every ``chunk_steps`` steps, as in jaxdem;
* insertion: LIGGGHTS' ``fix insert/pack`` (random, non-overlapping) inside the cylinder; jaxdem uses its
  own packing generator (both random loose packings of the same number of seeds).

jaxdem runs ``jaxdem.scenarios.lifted_cylinder.simulate_repose(..., rolling_model="cdt")`` in batches of
``--batch`` piles
(one process, as fast as it uses the machine).  Both codes' final piles are measured with THIS
project's measurement (``jaxdem.measure.pile.pile_angles``: ``repose_angle`` and ``image_repose_angle``, the
preset's n_slices, slice_width, n_views, plate radius).  Every finished pile is stored under ``--out``
(LIGGGHTS dump + JSON sidecar, jaxdem netCDF); a rerun resumes.  ``--rerun jaxdem`` (or ``liggghts``,
``both``) times that code again on the same scenario: its stored piles are moved aside first, the other
code's are reused (compare the two only when they ran at the same time of day: this VM's speed drifts).

Timing (whole machine): LIGGGHTS runs ``--jobs`` (default: the number of cores) independent 1-rank
runs at once, and (``--liggghts-mode both``) ``--mpi-piles`` piles again with ``mpirun -np <cores>``;
seconds per angle = pool wall time / piles; the faster way is LIGGGHTS' figure.  jaxdem: batch wall
time (compile included) / piles.

Usage:
    python benchmarks/lifted_cylinder_liggghts.py --json                  # the benchmark (long)
    python benchmarks/lifted_cylinder_liggghts.py --preset tiny --replicates 1 --settings default
    python benchmarks/lifted_cylinder_liggghts.py --report-only --json    # re-measure the stored piles
    python benchmarks/lifted_cylinder_liggghts.py --rerun jaxdem --json   # jaxdem timed again, LIGGGHTS reused
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT))
from pinned import core_share, single_thread_env  # noqa: E402

from jaxdem.scenarios.lifted_cylinder import liggghts as LIG  # noqa: E402
from jaxdem.scenarios.lifted_cylinder.liggghts import (  # noqa: E402,F401  (the benchmark's names, from the library)
    INPUT, NCLASSES, CYL_SEGMENTS, CYL_ROW, cylinder_name, cylinder_stl, find_liggghts as _find_liggghts,
    input_variables, liggghts_command, liggghts_version, parse_log, pile_from_dump, read_dump, read_stl,
    size_classes, template_text, with_insert_height, write_inputs)

DEFAULT_OUT = HERE / "out" / "lifted_cylinder_liggghts"
PAPER_OPTIMUM = {"friction_pw": 0.31, "friction_pp": 0.424, "rolling_friction_pp": 0.085}
DEFAULT_SETTINGS = [dict(PAPER_OPTIMUM), {**PAPER_OPTIMUM, "rolling_friction_pp": 0.05},
                    {**PAPER_OPTIMUM, "rolling_friction_pp": 0.12}]
CORES = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
# prime random seeds (> 10000) for fix insert/pack, one per replicate (the benchmark's own sequence; the
# library's engine derives them from jaxdem's packing seeds)
_PRIME_BASE = 104729


def log(msg=""):
    print(msg, file=sys.stderr, flush=True)


# ---- the scenario --------------------------------------------------------------------------------

def get_config(preset: str, **changes):
    """The jaxdem preset with ``rolling_model="cdt"`` (the model LIGGGHTS has)."""
    import dataclasses

    from jaxdem.scenarios.lifted_cylinder.config import ReposeConfig, get_preset

    if "rolling_model" not in {f.name for f in dataclasses.fields(ReposeConfig)}:
        raise RuntimeError("jaxdem.scenarios.lifted_cylinder.config.ReposeConfig has no rolling_model field: "
                           "cannot run jaxdem with cdt")
    return get_preset(preset, rolling_model="cdt", **changes)


def parse_settings(text: str | None) -> list:
    """``"name=v,name=v;name=v"`` -> list of dicts (each completed with the paper optimum); None/'default'
    -> the three default settings."""
    if text is None or text.strip() in ("", "default"):
        return [dict(s) for s in DEFAULT_SETTINGS]
    from jaxdem.scenarios.lifted_cylinder import PARAMETERS

    out = []
    for part in text.split(";"):
        part = part.strip()
        if not part:
            continue
        s = dict(PAPER_OPTIMUM)
        for kv in part.split(","):
            k, _, v = kv.partition("=")
            k = k.strip()
            if k not in PARAMETERS:
                raise ValueError(f"unknown parameter {k!r} in --settings; allowed: {list(PARAMETERS)}")
            s[k] = float(v)
        out.append(s)
    return out


def setting_label(s: dict) -> str:
    return ",".join(f"{k}={s[k]:g}" for k in sorted(s))


def full_params(s: dict) -> dict:
    """All nine parameters of a setting (jaxdem.scenarios.lifted_cylinder.DEFAULTS for the ones it does not set)."""
    from jaxdem.scenarios.lifted_cylinder import DEFAULTS, validate_parameters

    p = validate_parameters({**DEFAULTS, **s})
    return {k: float(v[0]) for k, v in p.items()}


def scenario(cfg, settings: list, insert_fraction: float = 0.25) -> dict:
    """Everything the LIGGGHTS twin needs from the preset (SI units), the same numbers jaxdem uses
    (:func:`jaxdem.scenarios.lifted_cylinder.liggghts.scenario` at the settings' time step)."""
    from jaxdem.scenarios.lifted_cylinder import time_step

    params = [full_params(s) for s in settings]
    dt = time_step(cfg, {k: [p[k] for p in params] for k in params[0]})
    return LIG.scenario(cfg, dt, insert_fraction)


def _primes_from(start: int, count: int) -> list:
    out, k = [], start
    while len(out) < count:
        k += 1
        if k > 1 and all(k % d for d in range(2, int(k**0.5) + 1)):
            out.append(k)
    return out


def insertion_seed(replicate: int) -> int:
    """Prime random seed of fix insert/pack for replicate r (the same for every setting)."""
    return _primes_from(_PRIME_BASE, replicate + 1)[-1]


def liggghts_variables(scn: dict, params: dict, replicate: int, outdir: Path, stem: str) -> dict:
    """The -var values of lifted_cylinder.in for one pile (replicate ``replicate``'s insertion seed, the
    twin's fixed size-class seed)."""
    return LIG.liggghts_variables(scn, params, insertion_seed(replicate), outdir, stem)


def find_liggghts():
    """The LIGGGHTS executable, or None."""
    try:
        return _find_liggghts()
    except LIG.LiggghtsNotFound:
        return None


def run_liggghts_pile(exe, scn: dict, params: dict, replicate: int, folder: Path, stem: str, ranks: int = 1,
                      extra: dict | None = None, timeout: float = 4 * 3600) -> dict:
    """Run one pile (:func:`jaxdem.scenarios.lifted_cylinder.liggghts.run_pile`); on success the dump
    ``stem.dump`` and sidecar ``stem.json`` are in ``folder``."""
    folder = Path(folder).resolve()
    pile = LIG.Pile(run=stem, replicate=replicate, params=params, scn=dict(scn), insert_seed=insertion_seed(replicate),
                    size_seed=LIG.SIZE_SEED, folder=folder, ranks=ranks, stem=stem)
    try:
        info = LIG.run_pile(exe, pile, timeout=timeout)
    except LIG.PileFailed as exc:
        raise RuntimeError(f"LIGGGHTS pile {stem} (np={ranks}) failed: {exc.failures[0][2]}") from None
    at_rest = info["phases"].get("rest", {}).get("ke", np.inf) < LIG.rest_energy(scn, params["density"])
    side = dict(stem=stem, replicate=replicate, params=params, ranks=ranks, wall_s=info["wall_s"],
                at_rest=bool(at_rest), insert_seed=pile.insert_seed, **{k: v for k, v in info.items()
                                                                          if k not in ("wall_s", "ranks")},
                **(extra or {}))
    (folder / f"{stem}.json").write_text(json.dumps(side, indent=1, default=str))
    return side


# ---- measurement -------------------------------------------------------------------------------

def measure_pile(xyz, radius, scn: dict, measure_image: bool = True) -> dict:
    """This project's pile angles (jaxdem.measure.pile.pile_angles) with the preset's settings, as jaxdem's
    own measurement of its piles (centre = cylinder axis)."""
    from jaxdem.measure.pile import pile_angles

    return pile_angles(np.asarray(xyz, float), np.asarray(radius, float), center=(0.0, 0.0),
                       plate_radius=scn["plate_extent"], n_slices=scn["n_slices"], slice_width=scn["slice_width"],
                       n_views=scn["n_views"], measure_image=measure_image)


# ---- jaxdem --------------------------------------------------------------------------------------

def jaxdem_pool(argv, todo, folder: Path, processes: int):
    """The piles ``todo`` [(setting, replicate)] in ``processes`` concurrent jaxdem processes (this script
    with ``--jaxdem-subset``), each pinned to its share of the cores with a single-threaded XLA; records
    the pool's wall time in ``folder/pools.jsonl`` (seconds per angle = wall / piles)."""
    import subprocess

    if not todo:
        return
    groups = [g for g in (todo[k::processes] for k in range(processes)) if g]
    base = [a for a in argv if a != "--json"]
    log(f"[jaxdem] {len(todo)} piles in {len(groups)} processes: {groups}")
    t0 = time.perf_counter()
    procs = []
    for k, g in enumerate(groups):
        env = single_thread_env()  # OpenBLAS/MKL threads now 1 as well (were left at the default)
        sub = ";".join(f"{i}:{r}" for i, r in g)
        cmd = ["taskset", "-c", ",".join(str(c) for c in core_share(k, len(groups))),
               sys.executable, str(Path(__file__).resolve()), *base, "--no-liggghts", "--jaxdem-processes", "1",
               "--jaxdem-subset", sub]
        procs.append(subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL))
    for pr in procs:
        if pr.wait() != 0:
            raise RuntimeError(f"jaxdem process failed (exit {pr.returncode})")
    wall = time.perf_counter() - t0
    with open(folder / "pools.jsonl", "a") as f:
        f.write(json.dumps(dict(mode=f"{len(groups)} processes", processes=len(groups), piles=len(todo),
                                wall_s=wall)) + "\n")
    log(f"[jaxdem] pool done in {wall:.0f} s ({wall / len(todo):.1f} s per angle, whole machine)")


def jaxdem_piles(cfg, scn, settings, replicates, folder: Path, batch: int, run: bool = True, subset=None) -> list:
    """Run the missing (setting, replicate) piles with jaxdem in batches of ``batch``; one netCDF per pile.
    ``subset``: only these (setting, replicate) piles."""
    from jaxdem.scenarios.lifted_cylinder import simulate_repose

    folder.mkdir(parents=True, exist_ok=True)
    todo = [(i, r) for i, s in enumerate(settings) for r in range(replicates)
            if not (folder / f"s{i}_r{r}.nc").exists() or
            json.loads(_nc_attr(folder / f"s{i}_r{r}.nc", "benchmark_setting")) != full_params(s)]
    if subset is not None:
        todo = [t for t in todo if t in subset]
    if run:
        for b0 in range(0, len(todo), batch):
            chunk = todo[b0:b0 + batch]
            params = {k: np.array([full_params(settings[i])[k] for i, _ in chunk]) for k in full_params(settings[0])}
            log(f"[jaxdem] batch of {len(chunk)} piles: {chunk}")
            t0 = time.perf_counter()
            # one replicate per run, packing seed 1000 r (packing='per_run', run id r): replicate r has the
            # same packing at every setting, whatever the batching
            ds = simulate_repose(params, preset=cfg, replicates=1, run_ids=np.array([r for _, r in chunk]),
                                 packing="per_run", dt=scn["dt"], progress=False, rolling_model="cdt")
            wall = time.perf_counter() - t0
            log(f"[jaxdem] batch done in {wall:.0f} s ({wall / len(chunk):.1f} s per angle)")
            for j, (i, r) in enumerate(chunk):
                one = ds.isel(run=[j])
                one.attrs["benchmark_setting"] = json.dumps(full_params(settings[i]))
                one.attrs["benchmark_batch"] = len(chunk)
                one.attrs["benchmark_batch_wall_s"] = wall
                tmp = folder / f"s{i}_r{r}.nc.tmp"
                one.to_netcdf(tmp)
                os.replace(tmp, folder / f"s{i}_r{r}.nc")
    return todo


def _nc_attr(path: Path, name: str):
    import xarray as xr

    with xr.open_dataset(path) as ds:
        return ds.attrs.get(name, "null")


def jaxdem_pile(path: Path):
    """(sphere centres (S, 3), radii (S,), attrs) of a stored jaxdem pile."""
    import xarray as xr

    with xr.open_dataset(path) as ds:
        xyz = ds["final_sphere_position"].values.reshape(-1, 3).astype(float)
        rad = ds["sphere_radius"].values.reshape(-1).astype(float)
        info = dict(wall_s=float(ds["wall_seconds"].values.reshape(-1)[0]), at_rest=bool(ds["at_rest"].values.all()),
                    batch=int(ds.attrs.get("benchmark_batch", 1)), simulated_time=float(ds["simulated_time"].values[0]),
                    versions=ds.attrs.get("versions"))
    return xyz, rad, info


# ---- the benchmark -------------------------------------------------------------------------------

def _pool(exe, scn, jobs_list, folder, jobs, ranks, tag):
    """Run the piles ``jobs_list`` [(setting index, replicate, params)] ``jobs`` at a time; returns the
    pool record (wall, piles) or None when nothing ran."""
    if not jobs_list:
        return None
    log(f"[liggghts] {len(jobs_list)} piles, {jobs} at a time, {ranks} rank(s) each ({tag})")
    t0 = time.perf_counter()
    done = 0
    with cf.ThreadPoolExecutor(max_workers=jobs) as ex:
        futs = {ex.submit(run_liggghts_pile, exe, scn, p, r, folder, f"s{i}_r{r}", ranks,
                          dict(setting_index=i, mode=tag, jobs=jobs)): (i, r) for i, r, p in jobs_list}
        for f in cf.as_completed(futs):
            side = f.result()
            done += 1
            log(f"[liggghts] {side['stem']} done: {side['wall_s']:.0f} s wall, {side['steps']} steps, "
                f"at rest {side['at_rest']}")
    wall = time.perf_counter() - t0
    rec = dict(mode=tag, jobs=jobs, ranks=ranks, piles=done, wall_s=wall, seconds_per_angle=wall / done,
               finished=time.strftime("%Y-%m-%dT%H:%M:%S"))
    with open(folder / "pools.jsonl", "a") as f:
        f.write(json.dumps(rec) + "\n")
    return rec


RERUN_CHOICES = ("jaxdem", "liggghts", "both")


def move_aside(folders, stamp=None) -> list:
    """Rename every existing folder of ``folders`` to ``<folder>.before-<stamp>`` (default: the UTC time,
    e.g. 20261218T160200); the stored piles stay on disk and a new run starts from an empty folder.
    Returns the new paths."""
    stamp = stamp or time.strftime("%Y%m%dT%H%M%S", time.gmtime())
    moved = []
    for f in map(Path, folders):
        if f.exists():
            dest = f.with_name(f"{f.name}.before-{stamp}")
            if dest.exists():
                raise SystemExit(f"--rerun: {dest} exists already; move it or wait a second")
            os.replace(f, dest)
            log(f"[rerun] {f} -> {dest}")
            moved.append(dest)
    return moved


def _pools(folder: Path) -> list:
    p = folder / "pools.jsonl"
    return [json.loads(ln) for ln in p.read_text().splitlines() if ln.strip()] if p.exists() else []


def _stats(a):
    a = [x for x in a if x is not None and np.isfinite(x)]
    return dict(n=len(a), mean=float(np.mean(a)) if a else None, sd=float(np.std(a, ddof=1)) if len(a) > 1 else None)


def _cpu_model():
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                return ln.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "?"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="reduced", help="jaxdem preset (default reduced)")
    ap.add_argument("--config", default="", help="preset changes, e.g. settle_time=0.1,rest_time=0.2")
    ap.add_argument("--settings", default=None,
                    help="';'-separated settings of 'name=value,...' (completed with the paper optimum "
                         "friction_pw=0.31,friction_pp=0.424,rolling_friction_pp=0.085); default: the optimum and "
                         "rolling_friction_pp 0.05 and 0.12")
    ap.add_argument("--replicates", type=int, default=3, help="packings per setting (default 3)")
    ap.add_argument("--batch", type=int, default=8, help="jaxdem piles per batch (default 8)")
    ap.add_argument("--jobs", type=int, default=CORES,
                    help="concurrent 1-rank LIGGGHTS runs (default: the number of cores)")
    ap.add_argument("--liggghts-mode", choices=("jobs", "mpi", "both"), default="both",
                    help="jobs: --jobs 1-rank runs at once; mpi: each pile with mpirun -np <cores>; both: all piles "
                         "as jobs and --mpi-piles piles again with mpirun (default)")
    ap.add_argument("--mpi-piles", type=int, default=2, help="piles re-run with mpirun in mode 'both' (default 2)")
    ap.add_argument("--ranks", type=int, default=CORES, help="MPI ranks of the mpi mode (default: the cores)")
    ap.add_argument("--insert-fraction", type=float, default=0.25,
                    help="solid fraction of the LIGGGHTS insertion region (sets its height; default 0.25; a pile "
                         "whose insertion falls short is rerun with a 1.5x taller region, up to 3 times)")
    ap.add_argument("--jaxdem-processes", type=int, default=1,
                    help="concurrent jaxdem processes, each pinned to its share of the cores with a single-threaded "
                         "XLA (default 1: one process using the machine as XLA likes); seconds per angle = wall of "
                         "the pool / piles")
    ap.add_argument("--jaxdem-subset", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--no-jaxdem", action="store_true")
    ap.add_argument("--no-liggghts", action="store_true")
    ap.add_argument("--no-image", action="store_true", help="skip the image/silhouette angles (faster report)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    ap.add_argument("--report-only", action="store_true", help="run nothing: measure and report the stored piles")
    ap.add_argument("--rerun", choices=RERUN_CHOICES, default=None,
                    help="time this code again: its stored piles in --out are first moved aside (to "
                         "<folder>.before-<UTC time>, never deleted); default: every stored pile is reused")
    ap.add_argument("--json", action="store_true", help="print one JSON line (last line of stdout)")
    a = ap.parse_args(argv)

    changes, base = {}, get_config(a.preset)
    for kv in filter(None, (x.strip() for x in a.config.split(","))):
        k, _, v = (x.strip() for x in kv.partition("="))
        old = getattr(base, k)  # AttributeError names an unknown field
        changes[k] = v if isinstance(old, str) else (v.lower() in ("1", "true", "yes") if isinstance(old, bool)
                                                     else type(old)(float(v)))
    cfg = get_config(a.preset, **changes)
    settings = parse_settings(a.settings)
    scn = scenario(cfg, settings, a.insert_fraction)
    tag = cfg.name + ("" if not changes else "_" + "_".join(f"{k}{v:g}" if isinstance(v, float) else f"{k}{v}"
                                                             for k, v in sorted(changes.items())))
    out = a.out / tag
    lig_dir, mpi_dir, jax_dir = out / "liggghts", out / "liggghts_mpi", out / "jaxdem"
    out.mkdir(parents=True, exist_ok=True)
    if a.rerun and a.jaxdem_subset is None and not a.report_only:  # the main process only, not its workers
        folders = {"jaxdem": [jax_dir], "liggghts": [lig_dir, mpi_dir]}
        move_aside([f for code in ("jaxdem", "liggghts") if a.rerun in (code, "both") for f in folders[code]])
    (out / "scenario.json").write_text(json.dumps(scn, indent=1))
    log(f"[scenario] {cfg.name}: {cfg.n_seeds} seeds, D = {cfg.cylinder_diameter * 1e3:.1f} mm, "
        f"dt = {scn['dt']:.4g} s, "
        f"settle <= {scn['nsettle']} steps, rest <= {scn['nrest']} steps, size classes "
        f"{np.round(scn['size_scales'], 4).tolist()}; {len(settings)} settings x {a.replicates} replicates -> {out}")

    exe = None if a.no_liggghts else find_liggghts()
    if exe is None and not a.no_liggghts and not a.report_only:
        log("LIGGGHTS not found (apt-get install -y liggghts): LIGGGHTS skipped")
    commands = {}
    if exe is not None:
        commands["liggghts_example"] = " ".join(liggghts_command(exe, liggghts_variables(
            scn, full_params(settings[0]), 0, lig_dir, "s0_r0")))
    commands["jaxdem"] = (f"jaxdem.scenarios.lifted_cylinder.simulate_repose(params, preset={cfg.name!r}, "
                          f"replicates=1, run_ids=r, "
                          f"packing='per_run', dt={scn['dt']:.6g}, rolling_model='cdt') in batches of {a.batch}")
    commands["benchmark"] = "python benchmarks/lifted_cylinder_liggghts.py " + " ".join(argv if argv is not None
                                                                                         else sys.argv[1:])

    # LIGGGHTS piles
    if exe is not None and not a.report_only:
        todo = []
        for i, s in enumerate(settings):
            p = full_params(s)
            for r in range(a.replicates):
                side = lig_dir / f"s{i}_r{r}.json"
                if not (side.exists() and (lig_dir / f"s{i}_r{r}.dump").exists()
                        and json.loads(side.read_text())["params"] == p):
                    todo.append((i, r, p))
        if a.liggghts_mode == "mpi":
            _pool(exe, scn, todo, lig_dir, 1, a.ranks, "mpi")
        else:
            _pool(exe, scn, todo, lig_dir, a.jobs, 1, "jobs")
        if a.liggghts_mode == "both" and a.mpi_piles > 0 and a.ranks < 2:
            log("[liggghts] one usable core: no mpirun comparison (--ranks 1)")
        elif a.liggghts_mode == "both" and a.mpi_piles > 0:
            p = full_params(settings[0])
            mtodo = [(0, r, p) for r in range(a.mpi_piles) if not (mpi_dir / f"s0_r{r}.dump").exists()]
            _pool(exe, scn, mtodo, mpi_dir, 1, a.ranks, "mpi")

    # jaxdem piles
    if not a.no_jaxdem and a.jaxdem_subset is not None:  # a worker of jaxdem_pool
        subset = [tuple(int(v) for v in t.split(":")) for t in a.jaxdem_subset.split(";")]
        jaxdem_piles(cfg, scn, settings, a.replicates, jax_dir, a.batch, subset=subset)
        return
    if not a.no_jaxdem and a.jaxdem_processes > 1 and not a.report_only:
        todo = jaxdem_piles(cfg, scn, settings, a.replicates, jax_dir, a.batch, run=False)
        jaxdem_pool(argv if argv is not None else sys.argv[1:], todo, jax_dir, a.jaxdem_processes)
    elif not a.no_jaxdem:
        jaxdem_piles(cfg, scn, settings, a.replicates, jax_dir, a.batch, run=not a.report_only)

    # measure everything stored
    report = dict(preset=cfg.name, config_changes=changes, scenario=scn, replicates=a.replicates,
                  settings={setting_label(s): full_params(s) for s in settings})
    angles, angles_image, piles = {}, {}, {}
    jax_walls = []
    for i, s in enumerate(settings):
        lab = setting_label(s)
        angles[lab] = {"jaxdem": [], "liggghts": []}
        angles_image[lab] = {"jaxdem": [], "liggghts": []}
        for r in range(a.replicates):
            d, side = lig_dir / f"s{i}_r{r}.dump", lig_dir / f"s{i}_r{r}.json"
            if d.exists() and side.exists() and json.loads(side.read_text())["params"] == full_params(s):
                info = json.loads(side.read_text())
                m = measure_pile(*pile_from_dump(d), scn, not a.no_image)
                angles[lab]["liggghts"].append(m["repose_angle"])
                angles_image[lab]["liggghts"].append(m["repose_angle_image"])
                piles[f"liggghts/s{i}_r{r}"] = dict(wall_s=info["wall_s"], at_rest=info["at_rest"],
                                                    steps=info["steps"], phases=info["phases"],
                                                    seeds_inserted=info.get("seeds_inserted"), **m)
            nc = jax_dir / f"s{i}_r{r}.nc"
            if nc.exists() and (not a.no_jaxdem or a.report_only) and \
                    json.loads(_nc_attr(nc, "benchmark_setting")) == full_params(s):
                xyz, rad, info = jaxdem_pile(nc)
                m = measure_pile(xyz, rad, scn, not a.no_image)
                angles[lab]["jaxdem"].append(m["repose_angle"])
                angles_image[lab]["jaxdem"].append(m["repose_angle_image"])
                jax_walls.append(info["wall_s"])
                piles[f"jaxdem/s{i}_r{r}"] = dict(wall_s=info["wall_s"], at_rest=info["at_rest"], batch=info["batch"],
                                                  simulated_time=info["simulated_time"], **m)
    for r in range(a.mpi_piles):
        d = mpi_dir / f"s0_r{r}.dump"
        if d.exists():
            info = json.loads((mpi_dir / f"s0_r{r}.json").read_text())
            m = measure_pile(*pile_from_dump(d), scn, not a.no_image)
            piles[f"liggghts_mpi/s0_r{r}"] = dict(wall_s=info["wall_s"], at_rest=info["at_rest"],
                                                  steps=info["steps"], **m)

    stored = _pools(lig_dir) + _pools(mpi_dir)
    pools = {mode: [p for p in stored if p["mode"] == mode] for mode in ("jobs", "mpi")}
    per_mode = {k: (sum(p["wall_s"] for p in v) / sum(p["piles"] for p in v)) if v else None
                for k, v in pools.items()}
    lig_best = min(((v, k) for k, v in per_mode.items() if v is not None), default=(None, None))
    jax_spa = float(np.mean(jax_walls)) if jax_walls else None
    jpools = _pools(jax_dir)  # multi-process pools: wall of the pool / piles (whole machine)
    if jpools and not a.no_jaxdem:
        jax_spa = sum(p["wall_s"] for p in jpools) / sum(p["piles"] for p in jpools)
        report["jaxdem_pools"] = jpools
    report.update(
        jaxdem_seconds_per_angle=jax_spa,
        liggghts_seconds_per_angle=lig_best[0],
        liggghts_best_mode=lig_best[1],
        liggghts_seconds_per_angle_by_mode=per_mode,
        ratio=(lig_best[0] / jax_spa) if (lig_best[0] and jax_spa) else None,
        angles=angles, angles_image=angles_image,
        angle_stats={lab: {code: _stats(v) for code, v in d.items()} for lab, d in angles.items()},
        angle_image_stats={lab: {code: _stats(v) for code, v in d.items()} for lab, d in angles_image.items()},
        piles=piles, liggghts_pools=pools,
        device=dict(cpu=_cpu_model(), cores=os.cpu_count(), cores_usable=CORES, machine=platform.machine()),
        commands=commands,
    )
    versions = {"python": platform.python_version(), "numpy": np.__version__}
    if exe is not None:
        versions["liggghts"] = liggghts_version(exe)
    try:
        import jax

        import jaxdem

        versions.update(jaxdem=getattr(jaxdem, "__version__", "?"), jax=jax.__version__)
        if not a.no_jaxdem:
            report["device"]["jax"] = str(jax.devices()[0])
    except Exception:  # noqa: BLE001
        pass
    report["versions"] = versions
    (out / "report.json").write_text(json.dumps(report, indent=1, default=float))

    for lab in angles:
        st = report["angle_stats"][lab]
        log(f"{lab}: " + "; ".join(f"{c} {v['mean']:.2f} +- {v['sd'] if v['sd'] is not None else float('nan'):.2f} deg "
                                   f"(n={v['n']})" if v["mean"] is not None else f"{c} -" for c, v in st.items()))
    log(f"seconds per angle: jaxdem {jax_spa}, LIGGGHTS {lig_best[0]} ({lig_best[1]}; by mode {per_mode}); "
        f"ratio {report['ratio']}")
    if a.json:
        print(json.dumps(report, default=float))
    return report


if __name__ == "__main__":
    main()
