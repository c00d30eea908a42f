"""``demcal observe CSV [--out FILE.nc] [--json]``: the observation Dataset from lab measurements.

CSV in long format (``quantity``, ``units``, and ``value`` per replicate or ``mean``/``sd``/``n``
per summary; see docs/observations.md). Raw inputs are turned into properties with Eq. 1-5 of
Tao et al. (2023). ``--paper`` uses the paper's reported values instead of a CSV. Prints a table
(or ``--json``: ``{quantity: {"mean", "sd", "se", "n", "units"}}``, NaN as null); ``--out``
writes the Dataset as netCDF for ``inference`` to read.
"""
from __future__ import annotations

import json
import math

from inference.cli import CLIError
from inference.cli._common import check_writable_file


def register(subparsers):
    p = subparsers.add_parser("observe", help="build the observation Dataset from a CSV of lab measurements",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("csv", nargs="?", metavar="CSV", help="CSV of raw replicates and/or summaries")
    p.add_argument("--paper", action="store_true", help="use the values reported by Tao et al. (2023)")
    p.add_argument("--photos", nargs="+", metavar="IMAGE",
                   help="measure these pile photos and use their mean, sd and n as the repose angle")
    p.add_argument("--repose-angle-sd", type=float, metavar="SD",
                   help="standard deviation (deg) of single repose-angle measurements, if the source has none")
    p.add_argument("--out", metavar="FILE.nc", help="write the Dataset as netCDF")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run)


def run(args) -> int:
    from inference.observations.dataset import (observations_from_csv, observations_table, paper_observations,
                                                with_repose_angle)

    if bool(args.csv) == bool(args.paper):
        raise CLIError("give a CSV file or --paper (one of them)")
    check_writable_file(args.out)  # before reading and measuring anything
    ds = paper_observations() if args.paper else observations_from_csv(args.csv)
    if args.photos:
        from inference.observations.photo import measure_photos

        if args.repose_angle_sd is not None:
            raise CLIError("give either --photos or --repose-angle-sd, not both")
        batch = measure_photos(args.photos)
        if batch.errors:
            e = batch.errors[0]
            raise CLIError(f"{len(batch.errors)} photo(s) failed, first {e.file}: {e.message}")
        ds = with_repose_angle(ds, batch.means, source="photos: " + ", ".join(m.file for m in batch.measurements),
                               note="measured with jaxdem.measure.image.measure_repose_image (default settings)")
    if args.repose_angle_sd is not None:
        if not (math.isfinite(args.repose_angle_sd) and args.repose_angle_sd > 0):
            raise CLIError(f"--repose-angle-sd must be > 0 deg, got {args.repose_angle_sd}")
        ds = with_repose_angle(ds, mean=float(ds["repose_angle_mean"]), sd=args.repose_angle_sd,
                               n=int(ds["repose_angle_n"]), source=ds["repose_angle_mean"].attrs.get("source", ""),
                               note="sd given on the command line")
    if args.out:
        from jaxdem.campaigns.store import write_atomic

        write_atomic(ds, args.out)  # a temporary file renamed into place: never a half-written file
    table = observations_table(ds)
    if args.json:
        out = {q: {"mean": row["mean"], "sd": row["sd"], "se": row["se"], "n": int(row["n"]), "units": row["units"]}
               for q, row in table.iterrows()}
        out = {q: {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}
               for q, d in out.items()}
        print(json.dumps(out, indent=2))
    else:
        print(f"{'quantity':<26} {'mean':>12} {'sd':>12} {'se':>12} {'n':>5}  units")
        for q, row in table.iterrows():
            print(f"{q:<26} {row['mean']:12.5g} {row['sd']:12.5g} {row['se']:12.5g} {int(row['n']):5d}  {row['units']}")
        print(f"source: {ds.attrs.get('source', '')}")
        if args.out:
            print(f"wrote {args.out}")
    return 0
