"""``demcal measure-photo IMAGE... [--overlay OUT.png] [--json]``: repose angle from side-view photos.

Each photo is thresholded (Otsu by default), the pile (largest dark object) is outlined with
OpenCV and its left and right flanks are fitted separately (see ``jaxdem.measure.image``).
Prints one line per photo and, for several photos, their mean, standard deviation and count.
A missing file or one that is not an image is bad input: a one-line error naming it, exit code 2,
nothing measured or written.  A photo that is read but cannot be measured (no pile found) gets an
error line naming it; the others are still measured, and the exit code is 1.

``--json`` prints, for one photo, ``{"file", "left", "right", "mean", "fit_r2", ...}``; for
several, ``{"images": [...], "summary": {"mean", "std", "n"}}`` (failed photos appear in
``images`` as ``{"file", "error"}``). ``--overlay OUT.png`` draws the contour and the fitted
lines on the photo; with several photos each gets ``OUT_<photo name>.png`` (or put
``{stem}`` in OUT). ``--out FILE.nc`` writes the per-photo angles as a Dataset. Angles in degrees.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from inference.cli import CLIError
from inference.cli._common import check_writable_file


def _clean(obj):
    """NaN/inf -> None so that the JSON is valid."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def overlay_path(template: str, image: str, several: bool) -> Path:
    """Where the overlay of ``image`` goes."""
    stem = Path(image).stem
    if "{stem}" in template:
        return Path(template.replace("{stem}", stem))
    t = Path(template)
    if not several:
        return t
    return t.with_name(f"{t.stem}_{stem}{t.suffix or '.png'}")


def register(subparsers):
    p = subparsers.add_parser("measure-photo", help="repose angle of a pile from side-view photos (OpenCV)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("images", nargs="+", metavar="IMAGE", help="photo file(s) of the pile, side view")
    p.add_argument("--overlay", metavar="OUT.png", help="write the photo with contour and fitted lines drawn on it")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--out", metavar="FILE.nc", help="write the per-photo angles as a netCDF Dataset (dim replicate)")
    p.add_argument("--threshold", type=float, metavar="V",
                   help="manual gray threshold in the image's units (default: Otsu's method)")
    p.add_argument("--mm-per-pixel", type=float, metavar="S", help="image scale, for heights and widths in mm")
    p.add_argument("--light-pile", action="store_true", help="the pile is brighter than the background")
    p.add_argument("--fit-band", type=float, nargs=2, metavar=("LO", "HI"), default=(0.15, 0.85),
                   help="fit each flank between these fractions of the pile height (default 0.15 0.85)")
    p.add_argument("--reference-line", type=float, nargs=4, metavar=("X1", "Y1", "X2", "Y2"),
                   help="two pixel points on the plate edge: corrects camera tilt, ignores the plate")
    p.add_argument("--reference-length-mm", type=float, metavar="L",
                   help="true length (mm) between the reference points: gives the scale")
    p.set_defaults(func=run)


def _settings(args) -> dict:
    lo, hi = args.fit_band
    if not (0 <= lo < hi <= 1):
        raise CLIError(f"--fit-band must satisfy 0 <= LO < HI <= 1, got {lo} {hi}")
    if args.mm_per_pixel is not None and not (math.isfinite(args.mm_per_pixel) and args.mm_per_pixel > 0):
        raise CLIError(f"--mm-per-pixel must be > 0, got {args.mm_per_pixel}")
    if args.threshold is not None and not math.isfinite(args.threshold):
        raise CLIError(f"--threshold must be a finite number, got {args.threshold}")
    if args.reference_length_mm is not None:
        if args.reference_line is None:
            raise CLIError("--reference-length-mm needs --reference-line")
        if args.mm_per_pixel is not None:
            raise CLIError("give either --mm-per-pixel or --reference-length-mm, not both")
        if not args.reference_length_mm > 0:
            raise CLIError(f"--reference-length-mm must be > 0, got {args.reference_length_mm}")
    kw = dict(threshold=args.threshold, dark_pile=not args.light_pile, mm_per_pixel=args.mm_per_pixel,
              fit_band=(lo, hi))
    if args.reference_line is not None:
        x1, y1, x2, y2 = args.reference_line
        kw["reference_line"] = ((x1, y1), (x2, y2))
        kw["reference_length_mm"] = args.reference_length_mm
    return kw


def _check_readable(images, read_image):
    """Every photo exists and decodes as an image, or one CLIError naming the first that does not."""
    for image in images:
        if not Path(image).is_file():
            raise CLIError(f"photo not found: {image}")
        try:
            read_image(image)
        except (ValueError, OSError) as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else "cannot be read as an image"
            raise CLIError(msg if image in msg else f"{image}: {msg}") from None


def run(args) -> int:
    from inference.observations.photo import PhotoBatch, PhotoError, measure_photo, read_image, save_overlay

    kw = _settings(args)
    check_writable_file(args.out)
    _check_readable(args.images, read_image)
    several = len(args.images) > 1
    records, measured, results, errors = [], [], [], []
    failed = 0
    for image in args.images:
        try:
            m = measure_photo(image, **kw)
            rec = m.as_dict()
            if args.overlay:
                out = overlay_path(args.overlay, image, several)
                save_overlay(out, read_image(image), m.result, label=Path(image).name)
                rec["overlay"] = str(out)
            measured.append(m.mean)
            results.append(m)
        except (ValueError, FileNotFoundError, OSError) as exc:
            msg = str(exc)
            rec = PhotoError(image, msg[len(image) + 2:] if msg.startswith(f"{image}: ") else msg).as_dict()
            print(f"demcal measure-photo: error: {image}: {rec['error']}", file=sys.stderr)
            failed += 1
            errors.append(PhotoError(image, rec["error"]))
        records.append(rec)

    n = len(measured)
    mean = sum(measured) / n if n else float("nan")
    std = math.sqrt(sum((a - mean) ** 2 for a in measured) / (n - 1)) if n > 1 else float("nan")
    summary = {"mean": mean, "std": std, "n": n}
    if args.out:
        if not results:
            raise CLIError(f"no photo could be measured: nothing to write to {args.out}")
        PhotoBatch(results, errors, settings=kw).to_dataset().to_netcdf(args.out)
    if args.json:
        out = {"images": records, "summary": summary} if several else records[0]
        print(json.dumps(_clean(out), indent=2))
    else:
        print(f"{'file':<32} {'left':>7} {'right':>7} {'mean':>7} {'fit_r2':>7}   (deg)")
        for rec in records:
            name = rec["file"] if len(rec["file"]) <= 32 else "..." + rec["file"][-29:]
            if "error" in rec:
                print(f"{name:<32} failed: {rec['error']}")
            else:
                print(f"{name:<32} {rec['left']:7.2f} {rec['right']:7.2f} {rec['mean']:7.2f} {rec['fit_r2']:7.4f}")
        if several:
            print(f"summary: mean {mean:.2f} deg, std {std:.2f} deg, n {n}"
                  + (f" ({failed} failed)" if failed else ""))
    return 1 if failed else 0
