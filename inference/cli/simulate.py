"""``demcal simulate --preset tiny|reduced|paper --set NAME=VALUE ... [--design CSV] [--replicates N]
[--out FILE.nc] [--json] [--quiet]``: the lifted-cylinder repose test in jaxdem.

Without ``--design`` one parameter set is run (the ``--set`` values, the rest at their defaults);
with ``--design CSV`` every row is a run (``--set`` fills columns the CSV lacks).  With ``--out`` the
runs go through a resumable campaign: each finished batch is appended to the netCDF file atomically and
a re-run of the same command skips the finished runs.  ``--json`` prints one object:
``{"repose_angle": [...], "repose_angle_image": [...], "runs": N, "replicates": R, "wall_seconds": S}``
(angles per run, mean over replicates, degrees; plus ``repose_angle_silhouette`` (whole-pile view),
``repose_angle_sd``, ``run``, ``preset``, ``out``).
"""
from __future__ import annotations

import json
import math
import time

from inference.cli import CLIError

PRESET_CHOICES = ("tiny", "reduced", "paper", "paper_100mm")


def register(subparsers):
    p = subparsers.add_parser("simulate", help="lifted-cylinder repose-angle simulation (jaxdem), batched",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="tiny", choices=PRESET_CHOICES,
                   help="configuration (default tiny; see docs/repose.md)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
                   help="a parameter value in SI units, e.g. friction_pp=0.42 or youngs_modulus=29.8e6 (repeatable)")
    p.add_argument("--config", dest="configs", action="append", default=[], metavar="FIELD=VALUE",
                   help="change a preset field, e.g. cylinder_diameter=0.1 or rest_time=1.5 (repeatable)")
    p.add_argument("--design", default=None, metavar="CSV", help="design CSV: one run per row, parameter columns")
    p.add_argument("--replicates", type=int, default=1, metavar="N", help="random packings per run (default 1)")
    p.add_argument("--seed", type=int, default=0, help="random seed of replicate 0 (default 0)")
    p.add_argument("--packing", default="shared", choices=["shared", "per_run"],
                   help="shared: replicate r uses one packing for every run (common random numbers); "
                        "per_run: every run and replicate gets its own packing (default shared)")
    p.add_argument("--batch-size", type=int, default=8, metavar="K", help="runs simulated together (default 8)")
    p.add_argument("--no-image", action="store_true", help="skip the image-based angle (rendered silhouettes)")
    p.add_argument("--out", default=None, metavar="FILE.nc", help="netCDF store (resumable campaign)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _parse_sets(items, what):
    out = {}
    for item in items:
        if "=" not in item:
            raise CLIError(f"{what} {item!r} is not NAME=VALUE")
        k, v = item.split("=", 1)
        k = k.strip()
        try:
            out[k] = float(v)
        except ValueError:
            raise CLIError(f"{what} {k}={v!r}: the value is not a number") from None
    return out


def _parse_configs(items):
    import dataclasses

    from jaxdem.presets import ReposeConfig

    types = {f.name: f.type for f in dataclasses.fields(ReposeConfig)}
    out = {}
    for item in items:
        if "=" not in item:
            raise CLIError(f"--config {item!r} is not FIELD=VALUE")
        k, v = (s.strip() for s in item.split("=", 1))
        if k not in types or k == "name":
            raise CLIError(f"--config {k!r} is not a preset field; allowed: {sorted(t for t in types if t != 'name')}")
        t = str(types[k])
        try:
            if "int" in t:
                out[k] = int(v)
            elif "float" in t:
                out[k] = float(v)
            elif "tuple" in t:
                out[k] = tuple(float(x) for x in v.split(","))
            else:
                out[k] = v
        except ValueError:
            raise CLIError(f"--config {k}={v!r}: cannot convert to {t}") from None
    return out


def run(args) -> int:
    import numpy as np

    from jaxdem.repose import PARAMETERS, run_repose_campaign, simulate_repose, validate_parameters

    sets = _parse_sets(args.sets, "--set")
    bad = [k for k in sets if k not in PARAMETERS]
    if bad:
        raise CLIError(f"--set {bad[0]!r} is not a parameter; allowed: {', '.join(PARAMETERS)}")
    validate_parameters(sets)  # range errors name the value
    configs = _parse_configs(args.configs)
    if args.replicates < 1:
        raise CLIError(f"--replicates {args.replicates} is out of range: allowed >= 1")
    if args.batch_size < 1:
        raise CLIError(f"--batch-size {args.batch_size} is out of range: allowed >= 1")
    t0 = time.perf_counter()
    if args.design is not None or args.out is not None:
        design = args.design if args.design is not None else {k: [v] for k, v in sets.items()} or {"friction_pp": [PARAMETERS["friction_pp"].default]}
        ds = run_repose_campaign(design, args.out or _tmp_store(), preset=args.preset, replicates=args.replicates,
                                 seed=args.seed, batch_size=args.batch_size, defaults=sets, quiet=args.quiet,
                                 measure_image=not args.no_image, packing=args.packing, **configs)
    else:
        ds = simulate_repose(sets, preset=args.preset, replicates=args.replicates, seed=args.seed,
                             progress=not args.quiet, measure_image=not args.no_image, packing=args.packing,
                             **configs)
    wall = time.perf_counter() - t0

    def listify(name):
        a = ds[name].mean("replicate").values if name in ds else np.full(ds.sizes["run"], np.nan)
        return [None if not math.isfinite(x) else round(float(x), 4) for x in a]

    sd = ds["repose_angle"].std("replicate", ddof=1).values if ds.sizes["replicate"] > 1 else np.full(ds.sizes["run"], np.nan)
    out = {
        "repose_angle": listify("repose_angle"),
        "repose_angle_image": listify("repose_angle_image"),
        "repose_angle_silhouette": listify("repose_angle_silhouette"),
        "runs": int(ds.sizes["run"]),
        "replicates": int(ds.sizes["replicate"]),
        "wall_seconds": round(wall, 3),
        "repose_angle_sd": [None if not math.isfinite(x) else round(float(x), 4) for x in sd],
        "run": [int(r) for r in ds["run"].values],
        "preset": args.preset,
        "out": args.out,
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(f"preset {args.preset}: {out['runs']} run(s) x {out['replicates']} replicate(s), {wall:.1f} s wall")
        print(f"{'run':>5} {'angle (geom)':>13} {'angle (image)':>14} {'silhouette':>11}  (deg)")
        nan = float("nan")
        for r, a, b, c in zip(out["run"], out["repose_angle"], out["repose_angle_image"],
                              out["repose_angle_silhouette"]):
            print(f"{r:>5} {nan if a is None else a:>13.2f} {nan if b is None else b:>14.2f} {nan if c is None else c:>11.2f}")
        if args.out:
            print(f"stored: {args.out}")
    return 0


def _tmp_store():
    import tempfile
    from pathlib import Path

    return Path(tempfile.mkdtemp(prefix="demcal-simulate-")) / "runs.nc"
