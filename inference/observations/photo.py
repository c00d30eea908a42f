"""Repose angle from photo files: reading, batches, overlays, a Dataset of the results.

The measurement itself is :func:`jaxdem.measure.image.measure_repose_image` (the
same routine measures jaxdem's rendered silhouettes); this module adds files:
errors name the file, and in a batch the other photos are still measured.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import cv2
import numpy as np
import xarray as xr

from jaxdem.measure.image import ImageReposeAngle, measure_repose_image

__all__ = [
    "PhotoMeasurement",
    "PhotoError",
    "PhotoBatch",
    "read_image",
    "measure_photo",
    "measure_photos",
    "draw_overlay",
    "save_overlay",
]


@dataclass(frozen=True, eq=False)
class PhotoMeasurement:
    """The repose angle measured on one photo file."""

    file: str
    result: ImageReposeAngle

    @property
    def mean(self) -> float:
        return self.result.mean

    def as_dict(self) -> dict:
        """JSON-friendly: file, left, right, mean, fit_r2 first, then the details."""
        r = self.result
        out = {"file": self.file, "left": r.left, "right": r.right, "mean": r.mean, "fit_r2": r.fit_r2}
        for key, value in r.as_dict().items():
            out.setdefault(key, value)
        return out


@dataclass(frozen=True)
class PhotoError:
    """A photo that could not be measured, and why."""

    file: str
    message: str

    def as_dict(self) -> dict:
        return {"file": self.file, "error": self.message}


@dataclass(frozen=True, eq=False)
class PhotoBatch:
    """Measurements of several photos (the paper averaged ten) and the files that failed."""

    measurements: list[PhotoMeasurement]
    errors: list[PhotoError]
    settings: dict = field(default_factory=dict)
    """Keyword arguments given to the measuring routine."""

    @property
    def ok(self) -> bool:
        """True if every photo was measured."""
        return not self.errors

    @property
    def means(self) -> np.ndarray:
        """Repose angle (deg) of each measured photo."""
        return np.array([m.mean for m in self.measurements], dtype=float)

    def summary(self) -> dict:
        """{"mean", "std", "n"} over the measured photos (std: sample sd, ddof = 1; NaN for n < 2)."""
        a = self.means
        n = int(a.size)
        return {
            "mean": float(a.mean()) if n else float("nan"),
            "std": float(a.std(ddof=1)) if n > 1 else float("nan"),
            "n": n,
        }

    def to_dataset(self) -> xr.Dataset:
        """Per-photo angles on dim ``replicate`` (coordinate ``file``), units and settings in attrs."""
        files = [m.file for m in self.measurements]

        def var(values, units, long_name):
            return xr.Variable(("replicate",), np.asarray(values, dtype=float),
                               attrs={"units": units, "long_name": long_name})

        rs = [m.result for m in self.measurements]
        ds = xr.Dataset(
            {
                "repose_angle": var([r.mean for r in rs], "degree", "repose angle (mean of the two flanks)"),
                "repose_angle_left": var([r.left for r in rs], "degree", "left flank angle"),
                "repose_angle_right": var([r.right for r in rs], "degree", "right flank angle"),
                "repose_angle_fit_se": var([0.5 * np.hypot(r.left_se, r.right_se) for r in rs], "degree",
                                           "standard error of this photo's angle from the line fits"),
                "fit_r2": var([r.fit_r2 for r in rs], "1", "R^2 of the two flank line fits (pooled)"),
                "height": var([r.height_px for r in rs], "pixel", "pile height above the base line"),
                "base_width": var([r.base_width_px for r in rs], "pixel", "pile width along the base line"),
            },
            coords={"replicate": np.arange(len(rs)), "file": ("replicate", files)},
        )
        s = self.summary()
        ds.attrs.update(
            title="Repose angle measured on side-view photos",
            method="jaxdem.measure.image.measure_repose_image: threshold, largest component, cv2.findContours, "
                   "flanks fitted separately on the straight part",
            settings=repr(self.settings),
            summary_mean_deg=s["mean"], summary_std_deg=s["std"], summary_n=s["n"],
            failed_files="; ".join(f"{e.file}: {e.message}" for e in self.errors),
        )
        return ds


def read_image(path) -> np.ndarray:
    """Read an image file (gray or colour, 8 or 16 bit) with OpenCV; a clear error naming the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such image file")
    data = np.fromfile(str(path), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_ANYDEPTH | cv2.IMREAD_ANYCOLOR) if data.size else None
    if image is None:
        raise ValueError(f"{path}: cannot read image (not an image file OpenCV can decode)")
    return image


def measure_photo(path, **kwargs) -> PhotoMeasurement:
    """Read one photo and measure its repose angle; keyword arguments go to ``measure_repose_image``.

    Raises ``ValueError`` (or ``FileNotFoundError``) whose message starts with the file name.
    """
    image = read_image(path)
    try:
        result = measure_repose_image(image, **kwargs)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return PhotoMeasurement(file=str(path), result=result)


def measure_photos(paths: Iterable, **kwargs) -> PhotoBatch:
    """Measure several photos; a photo that fails is recorded in ``errors`` and the rest still measured."""
    measurements, errors = [], []
    for path in paths:
        try:
            measurements.append(measure_photo(path, **kwargs))
        except (ValueError, FileNotFoundError, OSError) as exc:
            msg = str(exc)
            prefix = f"{path}: "
            errors.append(PhotoError(file=str(path), message=msg[len(prefix):] if msg.startswith(prefix) else msg))
    return PhotoBatch(measurements=measurements, errors=errors, settings=dict(kwargs))


def _to_bgr8(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype == bool:
        img = np.where(img, 0, 255).astype(np.uint8)  # pile drawn dark
    elif img.dtype != np.uint8:
        f = img.astype(np.float64)
        lo, hi = float(f.min()), float(f.max())
        img = np.zeros(f.shape, np.uint8) if hi <= lo else np.round((f - lo) / (hi - lo) * 255).astype(np.uint8)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    elif img.shape[2] == 1:
        img = cv2.cvtColor(img[:, :, 0], cv2.COLOR_GRAY2BGR)
    return img.copy()


def draw_overlay(image: np.ndarray, result: ImageReposeAngle, *, label: str | None = None) -> np.ndarray:
    """BGR uint8 copy of ``image`` with the pile contour (green), the fitted flank lines
    (red: thick over the fitted range, thin extended to base and apex), the base line
    (blue) and the angles written on it, so a person can check the measurement."""
    out = _to_bgr8(image)
    rows, cols = out.shape[:2]
    thick = max(1, int(round(min(rows, cols) / 300)))
    cv2.drawContours(out, [np.round(result.contour).astype(np.int32).reshape(-1, 1, 2)], -1, (0, 200, 0), thick)
    base = np.round(result.base_line).astype(int)
    cv2.line(out, tuple(base[0]), tuple(base[1]), (255, 120, 0), thick)
    lo, hi = result.fit_band
    span = hi - lo
    for seg in (result.left_line, result.right_line):
        p0, p1 = np.asarray(seg, float)
        # segment ends lie near heights lo and hi: extend to 0 and 1 of the pile height
        a = p0 + (p1 - p0) * (-lo / span)
        b = p0 + (p1 - p0) * (1 + (1 - hi) / span)
        cv2.line(out, tuple(np.round(a).astype(int)), tuple(np.round(b).astype(int)), (0, 0, 255), 1, cv2.LINE_AA)
        cv2.line(out, tuple(np.round(p0).astype(int)), tuple(np.round(p1).astype(int)), (0, 0, 255),
                 thick + 1, cv2.LINE_AA)
    text = f"left {result.left:.2f}  right {result.right:.2f}  mean {result.mean:.2f} deg  R2 {result.fit_r2:.3f}"
    if label:
        text = f"{label}: {text}"
    scale = max(0.4, min(rows, cols) / 900)
    cv2.putText(out, text, (10, int(30 * scale) + 5), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3 * thick,
                cv2.LINE_AA)
    cv2.putText(out, text, (10, int(30 * scale) + 5), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), thick,
                cv2.LINE_AA)
    return out


def save_overlay(path, image: np.ndarray, result: ImageReposeAngle, *, label: str | None = None) -> Path:
    """Write :func:`draw_overlay` to ``path`` (format from its suffix, e.g. .png)."""
    path = Path(path)
    try:
        ok = cv2.imwrite(str(path), draw_overlay(image, result, label=label))
    except cv2.error:
        ok = False
    if not ok:
        raise ValueError(f"{path}: cannot write overlay image (unknown suffix or unwritable folder)")
    return path

