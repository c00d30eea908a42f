"""Repose angle of a pile from a side-view image (photo or rendered silhouette).

One routine, :func:`measure_repose_image`, measures both the photographs of the
physical pile and the side silhouettes that jaxdem renders of simulated piles,
so that the physical and the simulated angle are measured in the same way
(Tao et al. 2023 processed their photos with Python/OpenCV: grayscale,
threshold, ``findContours``, straight lines on the edge).

The method, step by step:

1. grayscale (colour images are taken as OpenCV's BGR order), optional Gaussian
   blur against sensor noise;
2. threshold: Otsu's by default, after flattening uneven lighting with a smooth
   (quadratic) background fitted to the background pixels; or a manual value in
   the image's own gray units;
3. clean-up: morphological opening and closing, the largest connected component
   (loose seeds on the plate are not the pile), holes filled;
4. ``cv2.findContours``; the upper boundary (the topmost contour point of each
   pixel column), measured from the base line (the plate edge given as
   ``reference_line``, which also corrects a tilted camera, or else the lowest
   pile row);
5. the left and right flanks fitted separately with a robust (Huber) straight
   line on their straight part: the columns where the smoothed height lies in
   ``fit_band`` (by default 15 % to 85 % of the pile height): from the last
   column above 85 % to the first column below 15 % going outwards from the
   apex, which excludes the rounded (or flat, dented) top and the spread toe; selecting by column, not by height,
   keeps a ragged seed-sized edge from biasing the slope.

Angles are in degrees from the horizontal (the base line), positive for a pile.
Pixel coordinates are (x, y) = (column, row), row 0 at the top of the image.
This module uses numpy and OpenCV only and knows nothing about files or DEM.
"""
from __future__ import annotations

from dataclasses import dataclass, field, asdict
from typing import Sequence

import cv2
import numpy as np

__all__ = ["ImageReposeAngle", "measure_repose_image"]


@dataclass(frozen=True, eq=False)
class ImageReposeAngle:
    """Result of :func:`measure_repose_image`.

    Angles in degrees from the base line; lengths in pixels unless ``_mm``;
    point coordinates are (x, y) in the pixels of the input image (so they can
    be drawn on it directly, whatever tilt was corrected).
    """

    left: float
    """Angle of the left flank (deg)."""
    right: float
    """Angle of the right flank (deg)."""
    mean: float
    """Mean of the two flank angles (deg): the repose angle of this image."""
    left_se: float
    """Standard error (deg) of the left angle from the fit's scatter (edge correlation included)."""
    right_se: float
    """Standard error (deg) of the right angle."""
    fit_r2_left: float
    """Coefficient of determination of the left flank's straight line."""
    fit_r2_right: float
    """Coefficient of determination of the right flank's straight line."""
    fit_r2: float
    """Overall coefficient of determination of both flank fits (pooled sums of squares)."""
    residual_sd_left: float
    """Robust (MAD-based) standard deviation of the left-flank residuals (px, vertical)."""
    residual_sd_right: float
    """Robust (MAD-based) standard deviation of the right-flank residuals (px, vertical)."""
    n_left: int
    """Number of boundary columns in the left-flank fit (after outlier rejection)."""
    n_right: int
    """Number of boundary columns in the right-flank fit (after outlier rejection)."""
    threshold: float
    """Gray value used to binarise (NaN for a boolean mask). In the input's gray units; after
    background flattening, in those of the flattened image (background scaled to its median gray)."""
    tilt_deg: float
    """Tilt of the reference line that was corrected (deg, positive when it falls to the right; 0 without one)."""
    height_px: float
    """Pile height above the base line (px)."""
    base_width_px: float
    """Width of the pile along the base line (px)."""
    mm_per_pixel: float | None
    """Image scale (mm/px) if known, else None."""
    fit_band: tuple
    """(lo, hi) fractions of the pile height the flanks were fitted between."""
    apex: np.ndarray
    """(x, y) of the highest boundary point (px)."""
    left_line: np.ndarray
    """(2, 2) end points (x, y) of the fitted left line over its fitted range (px)."""
    right_line: np.ndarray
    """(2, 2) end points (x, y) of the fitted right line over its fitted range (px)."""
    base_line: np.ndarray
    """(2, 2) end points (x, y) of the base line under the pile (px)."""
    contour: np.ndarray = field(repr=False)
    """(N, 2) outer contour (x, y) of the pile (px), as returned by ``cv2.findContours``."""
    mask: np.ndarray = field(repr=False)
    """Boolean pile mask after clean-up (same shape as the image)."""

    @property
    def height_mm(self) -> float | None:
        """Pile height (mm) if the scale is known."""
        return None if self.mm_per_pixel is None else self.height_px * self.mm_per_pixel

    @property
    def base_width_mm(self) -> float | None:
        """Pile base width (mm) if the scale is known."""
        return None if self.mm_per_pixel is None else self.base_width_px * self.mm_per_pixel

    def as_dict(self) -> dict:
        """The scalar results as a JSON-friendly dict (no contour or mask)."""
        out = {}
        for key, value in asdict(self).items():
            if key in ("contour", "mask"):
                continue
            if isinstance(value, np.ndarray):
                value = value.tolist()
            elif isinstance(value, (np.floating, np.integer)):
                value = value.item()
            elif isinstance(value, tuple):
                value = list(value)
            out[key] = value
        out["height_mm"] = self.height_mm
        out["base_width_mm"] = self.base_width_mm
        return out


# ----------------------------------------------------------------------------- helpers


def _to_gray(image: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(gray float64, None) for an intensity image, (None, mask) for a boolean one."""
    arr = np.asarray(image)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.dtype == bool:
        if arr.ndim != 2:
            raise ValueError(f"a boolean image must be 2-D (rows, columns), got shape {arr.shape}")
        return None, arr
    if arr.ndim == 2:
        gray = arr.astype(np.float64)
    elif arr.ndim == 3 and arr.shape[2] in (3, 4):
        bgr = arr[:, :, :3].astype(np.float64)
        gray = 0.114 * bgr[:, :, 0] + 0.587 * bgr[:, :, 1] + 0.299 * bgr[:, :, 2]
    else:
        raise ValueError(
            f"image must be 2-D gray, or 3-D with 1, 3 (BGR) or 4 (BGRA) channels; got shape {arr.shape}"
        )
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"image must be numeric or boolean, got dtype {arr.dtype}")
    if not np.all(np.isfinite(gray)):
        raise ValueError("image contains NaN or infinite values")
    return gray, None


def _otsu(gray: np.ndarray, valid: np.ndarray | None = None) -> float:
    """Otsu's threshold of a float image, in its own units."""
    vals = gray if valid is None else gray[valid]
    lo, hi = float(vals.min()), float(vals.max())
    if hi - lo <= 0:
        raise ValueError("image has no contrast (all pixels have the same gray value): no pile found")
    u8 = np.clip(np.round((vals - lo) / (hi - lo) * 255.0), 0, 255).astype(np.uint8).reshape(-1, 1)
    t8, _ = cv2.threshold(u8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    # cv2 classifies value > t8 as foreground; the boundary between the classes is t8 + 0.5
    return lo + (float(t8) + 0.5) / 255.0 * (hi - lo)


def _fit_background(gray: np.ndarray, background: np.ndarray, degree: int = 2) -> np.ndarray | None:
    """Smooth polynomial surface fitted to the background pixels (None if not possible)."""
    rows, cols = gray.shape
    ys, xs = np.nonzero(background)
    if ys.size < 50:
        return None
    step = max(1, ys.size // 20000)
    ys, xs = ys[::step], xs[::step]
    u = xs / max(cols - 1, 1) * 2 - 1
    v = ys / max(rows - 1, 1) * 2 - 1
    terms = [(i, j) for i in range(degree + 1) for j in range(degree + 1 - i)]
    design = np.stack([u**i * v**j for i, j in terms], axis=1)
    coef, *_ = np.linalg.lstsq(design, gray[ys, xs], rcond=None)
    uu = np.linspace(-1, 1, cols)[None, :]
    vv = np.linspace(-1, 1, rows)[:, None]
    surf = sum(c * uu**i * vv**j for c, (i, j) in zip(coef, terms))
    if not np.all(surf > 0):
        return None
    return surf


def _running_median(values: np.ndarray, window: int) -> np.ndarray:
    window = max(1, int(window) | 1)
    if window == 1 or values.size < window:
        return values.copy()
    pad = window // 2
    padded = np.pad(values, pad, mode="edge")
    return np.median(np.lib.stride_tricks.sliding_window_view(padded, window), axis=1)


def _fit_flank(x: np.ndarray, y: np.ndarray, reject: float = 3.5):
    """Straight line y = a + b x through the flank points.

    Orthogonal least squares (``cv2.fitLine``, L2), then points further than
    ``reject`` robust (MAD) standard deviations from the line are dropped
    (a perched seed, a glint) and the line refitted. Plain least squares is
    kept for the bulk because a ragged seed edge is short-tailed noise, for
    which it is the most efficient of the fits tried (Huber, Tukey, Theil-Sen).
    """
    keep = np.ones(x.size, bool)
    for _ in range(3):
        pts = np.stack([x[keep], y[keep]], axis=1).astype(np.float32)
        vx, vy, x0, y0 = cv2.fitLine(pts, cv2.DIST_L2, 0, 0.01, 0.01).ravel()
        if abs(vx) < 1e-12:
            raise ValueError("flank fit is vertical")
        slope = float(vy / vx)
        intercept = float(y0 - slope * x0)
        resid = y - (intercept + slope * x)
        mad_sd = 1.4826 * float(np.median(np.abs(resid[keep] - np.median(resid[keep]))))
        new_keep = np.abs(resid - np.median(resid[keep])) <= reject * max(mad_sd, 0.5)
        if np.array_equal(new_keep, keep) or new_keep.sum() < max(5, x.size // 2):
            break
        keep = new_keep
    r = resid[keep]
    yk = y[keep]
    ss_res = float(np.sum(r**2))
    ss_tot = float(np.sum((yk - yk.mean()) ** 2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan")
    slope_se = _slope_se(x[keep], r)
    return slope, intercept, r2, ss_res, ss_tot, mad_sd, int(keep.sum()), slope_se


def _slope_se(x: np.ndarray, resid: np.ndarray) -> float:
    """Standard error of the fitted slope, inflated for residuals correlated along the edge.

    A ragged edge makes neighbouring columns' residuals alike (over about a
    seed size), so the columns are not independent: the ordinary least-squares
    variance is multiplied by 1 + 2 sum_k (1 - k/n) rho_k, summed over the
    lags k until the autocorrelation rho_k first drops to zero or below.
    """
    n = x.size
    if n < 4:
        return float("nan")
    sxx = float(np.sum((x - x.mean()) ** 2))
    s2 = float(np.sum(resid**2)) / (n - 2)
    order = np.argsort(x)
    e = resid[order] - resid.mean()
    denom = float(np.sum(e**2))
    inflation = 1.0
    if denom > 0:
        for k in range(1, n // 2):
            rho = float(np.sum(e[:-k] * e[k:])) / denom
            if rho <= 0:
                break
            inflation += 2.0 * (1.0 - k / n) * rho
    return float(np.sqrt(s2 / sxx * inflation)) if sxx > 0 else float("nan")


# ----------------------------------------------------------------------------- the steps


def _check_arguments(fit_band, blur_sigma, kernel_size, mm_per_pixel, reference_line,
                     reference_length_mm) -> tuple[float, float]:
    """Refuse bad arguments (ValueError naming the argument); return ``fit_band`` as two floats."""
    lo_frac, hi_frac = (float(v) for v in fit_band)
    if not (0.0 <= lo_frac < hi_frac <= 1.0):
        raise ValueError(f"fit_band must satisfy 0 <= lo < hi <= 1, got {fit_band!r}")
    if blur_sigma < 0:
        raise ValueError(f"blur_sigma must be >= 0, got {blur_sigma!r}")
    if int(kernel_size) < 1:
        raise ValueError(f"kernel_size must be >= 1, got {kernel_size!r}")
    if mm_per_pixel is not None and not (np.isfinite(mm_per_pixel) and mm_per_pixel > 0):
        raise ValueError(f"mm_per_pixel must be a positive number, got {mm_per_pixel!r}")
    if reference_length_mm is not None:
        if reference_line is None:
            raise ValueError("reference_length_mm needs reference_line")
        if mm_per_pixel is not None:
            raise ValueError("give either mm_per_pixel or reference_length_mm, not both")
        if not (np.isfinite(reference_length_mm) and reference_length_mm > 0):
            raise ValueError(f"reference_length_mm must be a positive number, got {reference_length_mm!r}")
    return lo_frac, hi_frac


@dataclass(frozen=True)
class _BaseFrame:
    """The base frame: u along the plate edge, v down, the plate edge through ``origin`` at v = 0."""

    alpha: float
    """Tilt of the plate edge (rad, positive when it falls to the right)."""
    origin: np.ndarray
    """(x, y) of the frame's origin in the image (px)."""

    def to_base(self, xy: np.ndarray) -> np.ndarray:
        """Image (x, y) -> base (u, v)."""
        ca, sa = np.cos(self.alpha), np.sin(self.alpha)
        d = xy - self.origin
        return np.stack([ca * d[:, 0] + sa * d[:, 1], -sa * d[:, 0] + ca * d[:, 1]], axis=1)

    def from_base(self, uv: np.ndarray) -> np.ndarray:
        """Base (u, v) -> image (x, y)."""
        ca, sa = np.cos(self.alpha), np.sin(self.alpha)
        uv = np.atleast_2d(uv)
        return np.stack([ca * uv[:, 0] - sa * uv[:, 1], sa * uv[:, 0] + ca * uv[:, 1]], axis=1) + self.origin

    def above(self, shape: tuple[int, int]) -> np.ndarray:
        """Boolean image of the pixels above the plate edge (v < 0)."""
        ca, sa = np.cos(self.alpha), np.sin(self.alpha)
        yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
        return (-sa * (xx - self.origin[0]) + ca * (yy - self.origin[1])) < 0.0


def _plate_edge_frame(reference_line) -> tuple[_BaseFrame, float]:
    """Base frame of the plate edge ``reference_line`` and the edge's length (px)."""
    ref = np.asarray(reference_line, dtype=float)
    if ref.shape != (2, 2) or not np.all(np.isfinite(ref)):
        raise ValueError(f"reference_line must be ((x1, y1), (x2, y2)) in pixels, got {reference_line!r}")
    if ref[1, 0] < ref[0, 0]:
        ref = ref[::-1]
    length_px = float(np.hypot(*(ref[1] - ref[0])))
    if length_px < 2:
        raise ValueError(f"reference_line points are too close ({length_px:.2f} px)")
    alpha = float(np.arctan2(ref[1, 1] - ref[0, 1], ref[1, 0] - ref[0, 0]))
    if abs(np.degrees(alpha)) > 45:
        raise ValueError(f"reference_line is tilted by {np.degrees(alpha):.1f} deg; allowed |tilt| <= 45")
    return _BaseFrame(alpha, ref[0]), length_px


def _flattened_otsu(gray: np.ndarray, dark_pile: bool, valid: np.ndarray | None) -> tuple[np.ndarray, float]:
    """Otsu's threshold after dividing out the uneven lighting: (flattened image, threshold).

    The background (the pixels away from a first guess of the pile) is fitted by a quadratic surface,
    divided out and rescaled to its median gray; twice, each time from the new threshold's pile.
    """
    work = gray
    t = _otsu(work, valid)
    for _ in range(2):
        pile_guess = (work < t) if dark_pile else (work > t)
        grown = cv2.dilate(pile_guess.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
        bg_pixels = ~grown if valid is None else (~grown & valid)
        surf = _fit_background(gray, bg_pixels)
        if surf is None:
            break
        work = gray / surf * float(np.median(surf))
        t = _otsu(work, valid)
    return work, t


def _threshold(gray: np.ndarray, *, threshold, dark_pile, blur_sigma, flatten_background,
               valid: np.ndarray | None) -> tuple[np.ndarray, float]:
    """Binarise a gray image: (pile pixels, the threshold used), blurred first if ``blur_sigma``."""
    if blur_sigma > 0:
        gray = cv2.GaussianBlur(gray, (0, 0), sigmaX=float(blur_sigma))
    work = gray
    if threshold is not None:
        if not np.isfinite(threshold):
            raise ValueError(f"threshold must be a finite gray value, got {threshold!r}")
        t = float(threshold)
    elif flatten_background:
        work, t = _flattened_otsu(gray, dark_pile, valid)
    else:
        t = _otsu(work, valid)
    return ((work < t) if dark_pile else (work > t)), float(t)


def _open_close(binary: np.ndarray, kernel_size: int, above: np.ndarray | None) -> np.ndarray:
    """Morphological opening then closing (uint8 0/1) with an elliptical element; 1 px: none."""
    m = binary.astype(np.uint8)
    k = int(kernel_size)
    if k > 1:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, kernel)
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, kernel)
        if above is not None:
            m &= above.astype(np.uint8)
    return m


def _largest_component(m: np.ndarray, min_area_fraction: float, why: str) -> tuple[np.ndarray, tuple]:
    """The largest 8-connected object (the pile, not loose seeds): (uint8 mask, (left, top, width, height))."""
    n_lab, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    if n_lab <= 1:
        raise ValueError(f"no pile found: nothing passes the threshold ({why})")
    areas = stats[1:, cv2.CC_STAT_AREA]
    best = 1 + int(np.argmax(areas))
    if areas[best - 1] < min_area_fraction * m.shape[0] * m.shape[1]:
        raise ValueError(f"no pile found: the largest object covers {areas[best - 1]} px, less than"
                         f" {min_area_fraction:g} of the image ({why})")
    box = tuple(int(stats[best, c]) for c in
                (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
    return (labels == best).astype(np.uint8), box


def _check_inside_image(box: tuple, cols: int, dark_pile: bool) -> None:
    """Refuse a pile touching the left, right or top border (its outline is cut off)."""
    x0, y0, w0, _ = box
    touching = [name for name, hit in (("left", x0 == 0), ("right", x0 + w0 == cols), ("top", y0 == 0)) if hit]
    if not touching:
        return
    hint = ""
    if len(touching) >= 2 or "top" in touching:
        hint = (" (is the pile darker than the background? dark_pile="
                f"{dark_pile}; a dark plate or backdrop needs reference_line or cropping)")
    raise ValueError(f"pile touches the {' and '.join(touching)} image border: cannot see its whole outline{hint}")


def _outer_contour(comp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.findContours`` outline of the pile: ((N, 2) float (x, y), the outline filled: holes closed)."""
    contours, _ = cv2.findContours(comp, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=cv2.contourArea)
    filled = np.zeros_like(comp)
    cv2.drawContours(filled, [contour], -1, 1, thickness=cv2.FILLED)
    return contour.reshape(-1, 2).astype(np.float64), filled.astype(bool)


@dataclass(frozen=True)
class _UpperBoundary:
    """The pile's upper boundary in the base frame, one value per pixel column."""

    u: np.ndarray
    """Column positions along the base line (px)."""
    height: np.ndarray
    """Height of the topmost contour point above the base line in each column (px)."""
    base_v: float
    """v of the base line (0 on the plate edge; else the lowest pile row)."""

    def v(self, i0: int, i1: int) -> np.ndarray:
        """v (down) of the boundary in the columns i0..i1."""
        return self.base_v - self.height[i0:i1 + 1]


def _upper_boundary(pts: np.ndarray, frame: _BaseFrame, on_plate_edge: bool) -> _UpperBoundary:
    """Topmost contour point of each column of the base frame, measured from the base line."""
    uv = frame.to_base(pts)
    col = np.round(uv[:, 0]).astype(np.int64)
    c0 = int(col.min())
    ncol = int(col.max()) - c0 + 1
    top = np.full(ncol, np.inf)
    np.minimum.at(top, col - c0, uv[:, 1])
    have = np.isfinite(top)
    base_v = 0.0 if on_plate_edge else float(uv[:, 1].max())
    boundary = _UpperBoundary(np.arange(c0, c0 + ncol, dtype=np.float64)[have], base_v - top[have], base_v)
    if float(boundary.height.max()) <= 0:
        raise ValueError("no pile found above the reference line")
    return boundary


def _apex_column(smooth: np.ndarray) -> int:
    """Index of the apex: the middle of the columns at the smoothed maximum height."""
    at_max = np.nonzero(smooth >= float(smooth.max()) - 1e-9)[0]
    return int(at_max[len(at_max) // 2]) if at_max.size else int(np.argmax(smooth))


def _flank_columns(smooth: np.ndarray, apex_i: int, lo_h: float, hi_h: float, direction: int) -> tuple[int, int]:
    """(first, last) column of the straight part of the flank on the side ``direction`` (-1 left, +1 right).

    From the apex outwards to the toe (the first column below ``lo_h``); the flank starts after the
    LAST column at or above ``hi_h`` before the toe, so a dip in a flat or ragged top is not taken for
    the flank.
    """
    i = apex_i
    last_hi = apex_i
    while 0 <= i < smooth.size and smooth[i] >= lo_h:
        if smooth[i] >= hi_h:
            last_hi = i
        i += direction
    end = i - direction
    start = last_hi + direction
    return (end, start) if direction < 0 else (start, end)


@dataclass(frozen=True)
class _FlankFit:
    """The straight line fitted to one flank."""

    angle: float
    se: float
    r2: float
    sd: float
    n: int
    ss_res: float
    ss_tot: float
    segment: np.ndarray
    """(2, 2) end points (x, y) in the image (px)."""


def _fit_flank_angle(side: str, u: np.ndarray, v: np.ndarray, frame: _BaseFrame) -> _FlankFit:
    """Angle (deg from the base line) of the straight line through one flank's boundary (u, v)."""
    slope, intercept, r2, ss_res, ss_tot, mad_sd, n_used, slope_se = _fit_flank(u, v)
    # left flank rises to the right (v decreases), right flank falls (v increases)
    angle = float(np.degrees(np.arctan(-slope if side == "left" else slope)))
    if angle <= 0:
        raise ValueError(f"{side} flank does not rise toward the apex (fitted angle {angle:.2f} deg): no pile shape")
    seg_uv = np.array([[u[0], intercept + slope * u[0]], [u[-1], intercept + slope * u[-1]]])
    # d(angle)/d(slope) = cos^2(angle)
    se = float(np.degrees(slope_se) * np.cos(np.radians(angle)) ** 2)
    return _FlankFit(angle, se, r2, mad_sd, n_used, ss_res, ss_tot, frame.from_base(seg_uv))


def _fit_both_flanks(boundary: _UpperBoundary, apex_i: int, smooth: np.ndarray, fit_band: tuple[float, float],
                     min_flank_points: int, frame: _BaseFrame) -> dict[str, _FlankFit]:
    """Left and right flank fitted separately on their columns within ``fit_band`` of the pile height."""
    lo_frac, hi_frac = fit_band
    h_s = float(smooth.max())
    fits = {}
    for side, direction in (("left", -1), ("right", +1)):
        i0, i1 = _flank_columns(smooth, apex_i, lo_frac * h_s, hi_frac * h_s, direction)
        npts = i1 - i0 + 1
        if npts < min_flank_points:
            raise ValueError(
                f"{side} flank too short to fit: {max(npts, 0)} columns between {lo_frac:g} and"
                f" {hi_frac:g} of the pile height (need {min_flank_points})"
            )
        fits[side] = _fit_flank_angle(side, boundary.u[i0:i1 + 1], boundary.v(i0, i1), frame)
    return fits


def _pooled_r2(fits: dict[str, _FlankFit]) -> float:
    """Coefficient of determination of both flank fits together (pooled sums of squares)."""
    ss_res = ss_tot = 0.0
    for fit in fits.values():
        ss_res += fit.ss_res
        ss_tot += fit.ss_tot
    return 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan")


# ----------------------------------------------------------------------------- main routine


def measure_repose_image(
    image: np.ndarray,
    *,
    threshold: float | None = None,
    dark_pile: bool = True,
    mm_per_pixel: float | None = None,
    reference_line: Sequence[Sequence[float]] | None = None,
    reference_length_mm: float | None = None,
    fit_band: tuple[float, float] = (0.15, 0.85),
    blur_sigma: float = 1.0,
    kernel_size: int = 3,
    flatten_background: bool = True,
    min_area_fraction: float = 0.005,
    min_flank_points: int = 10,
) -> ImageReposeAngle:
    """Measure the repose angle of the pile in one side-view image.

    Parameters
    ----------
    image
        2-D gray image, or 3-D BGR/BGRA image (any numeric dtype; gray units are
        the image's own, e.g. 0-255 for uint8). A boolean 2-D array is taken as
        the pile mask itself (True = pile): ``threshold``, ``dark_pile``, blur
        and background flattening are then not used (rendered silhouettes).
    threshold
        Manual binarisation threshold in the image's gray units; None: Otsu's
        method (after background flattening if ``flatten_background``).
    dark_pile
        True if the pile is darker than the background (dark seeds on a light
        backdrop); False for a bright pile (e.g. a silhouette rendered as 1 on 0).
    mm_per_pixel
        Image scale (mm per pixel), > 0; only the lengths in mm use it.
    reference_line
        ((x1, y1), (x2, y2)): two points (px) on the plate edge the pile stands
        on. Its tilt is corrected (angles are measured from this line) and
        everything below it is ignored (the plate itself).
    reference_length_mm
        True length (mm) between the two reference points: gives the scale.
        Do not pass together with ``mm_per_pixel``.
    fit_band
        (lo, hi) fractions of the pile height between which each flank is
        fitted, 0 <= lo < hi <= 1: excludes the toe (below lo) and the apex (above hi).
    blur_sigma
        Gaussian blur (px) before thresholding, >= 0 (0: none).
    kernel_size
        Size (px) of the elliptical opening/closing element, >= 1 (1: none).
    flatten_background
        With Otsu's threshold, first divide out a quadratic background fitted
        to the background pixels (corrects uneven lighting).
    min_area_fraction
        Smallest pile area accepted, as a fraction of the image area.
    min_flank_points
        Fewest boundary columns accepted in each flank fit.

    Returns
    -------
    ImageReposeAngle
        Left, right and mean angle (degrees, from the plate edge), their standard errors, fit R^2, the
        fitted lines, apex and contour in image pixels, heights in px (and mm when the scale is known).

    Raises
    ------
    ValueError
        For bad arguments, an image with no pile, a pile touching the left,
        right or top image border, or flanks too short to fit.
    """
    lo_frac, hi_frac = _check_arguments(fit_band, blur_sigma, kernel_size, mm_per_pixel, reference_line,
                                        reference_length_mm)
    mask = _pile_mask(image, threshold=threshold, dark_pile=dark_pile, mm_per_pixel=mm_per_pixel,
                      reference_line=reference_line, reference_length_mm=reference_length_mm, blur_sigma=blur_sigma,
                      kernel_size=kernel_size, flatten_background=flatten_background,
                      min_area_fraction=min_area_fraction)
    boundary = _upper_boundary(mask.contour, mask.frame, on_plate_edge=reference_line is not None)
    smooth = _running_median(boundary.height, window=max(5, int(0.01 * boundary.u.size)))
    apex_i = _apex_column(smooth)
    fits = _fit_both_flanks(boundary, apex_i, smooth, (lo_frac, hi_frac), min_flank_points, mask.frame)
    return _result(fits, boundary, apex_i, mask.frame, mask.contour, mask.filled, threshold=mask.threshold,
                   mm_per_pixel=mask.mm_per_pixel, fit_band=(lo_frac, hi_frac))


@dataclass
class _PileMask:
    """The pile found in an image: ``contour`` (K, 2) px of its outer boundary, ``filled`` its filled mask
    (rows, cols) bool, ``frame`` the plate-edge frame, ``threshold`` the gray level used (NaN for a given
    mask), ``mm_per_pixel`` the scale (None: unknown)."""

    contour: np.ndarray
    filled: np.ndarray
    frame: _BaseFrame
    threshold: float
    mm_per_pixel: float | None


def _pile_mask(image: np.ndarray, *, threshold, dark_pile: bool, mm_per_pixel, reference_line, reference_length_mm,
               blur_sigma: float, kernel_size: int, flatten_background: bool, min_area_fraction: float) -> _PileMask:
    """Steps 1-4 of :func:`measure_repose_image`: gray image (or given mask), plate-edge frame and scale,
    threshold, opening/closing, the largest component and its outer contour (arguments as there).

    Returns
    -------
    _PileMask
        The pile's contour and mask (image pixels), the frame, the threshold used and the scale (mm/px).
    """
    gray, mask0 = _to_gray(image)
    rows, cols = (gray if gray is not None else mask0).shape
    if rows < 16 or cols < 16:
        raise ValueError(f"image too small ({rows} x {cols} px); need at least 16 x 16")

    frame, above = _BaseFrame(0.0, np.zeros(2)), None
    if reference_line is not None:
        frame, length_px = _plate_edge_frame(reference_line)
        above = frame.above((rows, cols))
        if reference_length_mm is not None:
            mm_per_pixel = float(reference_length_mm) / length_px

    if mask0 is not None:  # a rendered silhouette: the mask itself, no clean-up
        binary, used_threshold, k = mask0.copy(), float("nan"), 1
    else:
        binary, used_threshold = _threshold(gray, threshold=threshold, dark_pile=dark_pile, blur_sigma=blur_sigma,
                                            flatten_background=flatten_background, valid=above)
        k = kernel_size
    if above is not None:
        binary &= above
    comp, box = _largest_component(_open_close(binary, k, above), min_area_fraction,
                                   f"threshold {used_threshold:.4g}, dark_pile={dark_pile}")
    _check_inside_image(box, cols, dark_pile)
    pts, filled = _outer_contour(comp)
    return _PileMask(pts, filled, frame, used_threshold, mm_per_pixel)


def _result(fits: dict[str, _FlankFit], boundary: _UpperBoundary, apex_i: int, frame: _BaseFrame,
            contour: np.ndarray, mask: np.ndarray, *, threshold: float, mm_per_pixel, fit_band) -> ImageReposeAngle:
    """The measurement as an :class:`ImageReposeAngle` (points back in image pixels)."""
    left, right = fits["left"], fits["right"]
    u, base_v = boundary.u, boundary.base_v
    return ImageReposeAngle(
        left=left.angle, right=right.angle, mean=0.5 * (left.angle + right.angle),
        left_se=left.se, right_se=right.se,
        fit_r2_left=left.r2, fit_r2_right=right.r2, fit_r2=_pooled_r2(fits),
        residual_sd_left=left.sd, residual_sd_right=right.sd,
        n_left=left.n, n_right=right.n,
        threshold=threshold,
        tilt_deg=float(np.degrees(frame.alpha)),
        height_px=float(boundary.height.max()),
        base_width_px=float(u[-1] - u[0] + 1),
        mm_per_pixel=None if mm_per_pixel is None else float(mm_per_pixel),
        fit_band=fit_band,
        apex=frame.from_base(np.array([[u[apex_i], base_v - boundary.height[apex_i]]]))[0],
        left_line=left.segment,
        right_line=right.segment,
        base_line=frame.from_base(np.array([[u[0], base_v], [u[-1], base_v]])),
        contour=contour,
        mask=mask,
    )
