"""Synthetic side-view photos of a seed pile with known flank angles.

For checking a photo set-up or the repose-angle routine: the image has a
dark pile with exactly known left and right flank angles on a plate, and
optionally the nuisances of a real photo (uneven lighting, sensor noise, blur,
a ragged seed-sized edge, a rounded apex, bright seed texture, loose seeds
beside the pile, a tilted camera). It does not use the measuring routine.

Coordinates are pixels (x = column, y = row, row 0 at the top).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = ["SyntheticPile", "synthetic_pile_image"]


@dataclass(frozen=True, eq=False)
class SyntheticPile:
    """A generated image and its ground truth."""

    image: np.ndarray
    """uint8 image: (rows, cols) gray, or (rows, cols, 3) BGR if ``color``."""
    left_deg: float
    """True left flank angle from the plate (deg)."""
    right_deg: float
    """True right flank angle from the plate (deg)."""
    height_px: float
    """Height of the (unrounded) cone above the plate (px)."""
    plate_line: np.ndarray
    """(2, 2) two points (x, y) on the plate's top edge in the final (possibly tilted) image (px)."""
    mm_per_pixel: float
    """Scale of the image (mm/px)."""
    tilt_deg: float
    """Camera tilt applied (deg, counter-clockwise as displayed)."""
    params: dict = field(default_factory=dict)
    """All generator arguments, the random seed included."""

    @property
    def mean_deg(self) -> float:
        return 0.5 * (self.left_deg + self.right_deg)

    @property
    def plate_length_mm(self) -> float:
        """Length (mm) between the two ``plate_line`` points."""
        return float(np.hypot(*(self.plate_line[1] - self.plate_line[0]))) * self.mm_per_pixel


def _outline(left_deg, right_deg, height, x_left_toe, base_y, apex_radius, n_arc=64):
    """Pile outline (toe, [arc], toe) in pixel coordinates and the cone apex."""
    tl, tr = np.radians(left_deg), np.radians(right_deg)
    apex = np.array([x_left_toe + height / np.tan(tl), base_y - height])
    toe_l = np.array([x_left_toe, base_y])
    toe_r = np.array([apex[0] + height / np.tan(tr), base_y])
    if apex_radius <= 0:
        return np.array([toe_l, apex, toe_r]), apex
    dl = np.array([-np.cos(tl), np.sin(tl)])  # from apex down the left flank
    dr = np.array([np.cos(tr), np.sin(tr)])
    half = 0.5 * (np.pi - tl - tr)  # half of the interior apex angle
    t = apex_radius / np.tan(half)
    bis = dl + dr
    bis /= np.linalg.norm(bis)
    centre = apex + apex_radius / np.sin(half) * bis
    pl, pr = apex + t * dl, apex + t * dr
    phi_l = np.arctan2(pl[1] - centre[1], pl[0] - centre[0])
    phi_r = np.arctan2(pr[1] - centre[1], pr[0] - centre[0])
    phi = np.linspace(phi_l, phi_r, n_arc)
    arc = centre + apex_radius * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    return np.vstack([toe_l, arc, toe_r]), apex


def _resample(poly: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``spacing`` px along a polyline, with their outward normals (up-ish)."""
    seg = np.diff(poly, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0], np.cumsum(seg_len)])
    s = np.arange(0, cum[-1], spacing)
    idx = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    frac = (s - cum[idx]) / seg_len[idx]
    pts = poly[idx] + frac[:, None] * seg[idx]
    tang = seg[idx] / seg_len[idx, None]
    normal = np.stack([tang[:, 1], -tang[:, 0]], axis=1)  # outward (upward) for a left-to-right outline
    return pts, normal


def synthetic_pile_image(
    left_deg: float = 30.0, right_deg: float | None = None, *, shape: tuple[int, int] = (600, 1000),
    height: float | None = None, seed_px: float = 10.0, ragged: bool = True, apex_radius: float = 0.0,
    loose_seeds: int = 0, texture: bool = True, lighting: float = 0.0, noise_sd: float = 0.0,
    blur_sigma: float = 0.0, tilt_deg: float = 0.0, color: bool = False, mm_per_pixel: float = 0.25,
    pile_gray: float = 40.0, background_gray: float = 215.0, plate_gray: float = 165.0, supersample: int = 4,
    seed: int = 0,
) -> SyntheticPile:
    """Draw a side-view photo of a dark seed pile with known flank angles.

    Parameters
    ----------
    left_deg, right_deg
        Flank angles from the plate (deg), each in (0, 80); ``right_deg``
        defaults to ``left_deg``.
    shape
        (rows, cols) of the image (px).
    height
        Cone height (px); default: as high as fits with margins.
    seed_px
        Seed size (px): the length of the seeds that make the ragged edge and
        the loose seeds (seed length : width = 3 : 2 like green onion seeds).
    ragged
        Build the edge from seeds sticking out of and dented into the outline.
    apex_radius
        Radius (px) of the circular rounding of the apex (0: sharp).
    loose_seeds
        Number of loose seeds lying on the plate beside the pile (not touching it).
    texture
        Brighter glints of single seeds inside the pile.
    lighting
        Strength in [0, 0.9) of uneven lighting (a left-to-right gradient and
        vignetting multiplying the image by down to ``1 - lighting``).
    noise_sd
        Gaussian sensor noise (gray levels, 0-255 scale).
    blur_sigma
        Gaussian defocus blur (px).
    tilt_deg
        Camera tilt: the image is rotated by this angle (deg, counter-clockwise
        as displayed); ``plate_line`` gives the tilted plate edge.
    color
        Return a BGR image (warm backdrop) instead of gray.
    mm_per_pixel
        Scale recorded in the result (mm/px).
    pile_gray, background_gray, plate_gray
        Gray levels (0-255) of seeds, backdrop and plate under even lighting.
    supersample
        Drawing resolution factor for anti-aliased edges.
    seed
        Random seed (recorded in ``params``).

    Returns
    -------
    SyntheticPile
        The image and its ground truth.

    Steps: check the arguments (:func:`_check_arguments`), the cone's height and outline
    (:func:`_pile_geometry`), the pile's cover and glint masks drawn ``supersample`` times larger
    (:func:`_draw_masks`), the gray levels under the lighting (:func:`_shade`), the camera's tilt, blur and
    noise (:func:`_camera`), and the conversion to an 8-bit gray or BGR image (:func:`_to_uint8`).
    """
    params = dict(locals())
    right_deg = left_deg if right_deg is None else right_deg
    rows, cols = _check_arguments(left_deg, right_deg, shape, lighting, supersample)
    rng = np.random.default_rng(seed)
    base_y = 0.78 * rows
    height, outline = _pile_geometry(left_deg, right_deg, height, apex_radius, rows, cols, base_y, seed_px)
    cover, glints = _draw_masks(outline, base_y, rows, cols, seed_px, int(supersample), rng,
                                ragged=ragged, texture=texture, loose_seeds=loose_seeds)
    img = _shade(cover, glints, base_y, lighting, pile_gray, background_gray, plate_gray)
    img, plate_line = _camera(img, base_y, tilt_deg, blur_sigma, noise_sd, rng)
    return SyntheticPile(
        image=_to_uint8(img, color), left_deg=float(left_deg), right_deg=float(right_deg),
        height_px=float(height), plate_line=plate_line, mm_per_pixel=float(mm_per_pixel),
        tilt_deg=float(tilt_deg), params=params,
    )


def _check_arguments(left_deg: float, right_deg: float, shape, lighting: float, supersample: int) -> tuple[int, int]:
    """Refuse arguments the generator cannot draw.

    Parameters
    ----------
    left_deg, right_deg, shape, lighting, supersample
        As :func:`synthetic_pile_image` (``right_deg`` already defaulted).

    Returns
    -------
    tuple of int
        ``(rows, cols)``.

    Raises
    ------
    ValueError
        Naming the bad argument.
    """
    for name, ang in (("left_deg", left_deg), ("right_deg", right_deg)):
        if not (0 < ang < 80):
            raise ValueError(f"{name} must be in (0, 80) degrees, got {ang!r}")
    rows, cols = (int(v) for v in shape)
    if rows < 64 or cols < 64:
        raise ValueError(f"shape must be at least (64, 64), got {shape!r}")
    if not (0 <= lighting < 0.9):
        raise ValueError(f"lighting must be in [0, 0.9), got {lighting!r}")
    if supersample < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample!r}")
    return rows, cols


def _pile_geometry(left_deg, right_deg, height, apex_radius, rows, cols, base_y, seed_px):
    """The cone's height (default: as high as fits with margins) and its outline, centred in the image.

    Parameters
    ----------
    left_deg, right_deg, height, apex_radius, seed_px
        As :func:`synthetic_pile_image`.
    rows, cols : int
        Image size (px).
    base_y : float
        Row of the plate's top edge (px).

    Returns
    -------
    tuple
        ``(height, outline)``: the height (px) and the outline (n, 2) from the left toe to the right toe.
    """
    margin = 0.06 * cols + 3 * seed_px
    cot_sum = 1 / np.tan(np.radians(left_deg)) + 1 / np.tan(np.radians(right_deg))
    h_fit = min((cols - 2 * margin) / cot_sum, base_y - 0.08 * rows - seed_px)
    height = h_fit if height is None else float(height)
    if height <= 0 or height > h_fit + 1e-9:
        raise ValueError(f"height must be in (0, {h_fit:.1f}] px for this shape and these angles, got {height!r}")
    x_left_toe = 0.5 * (cols - height * cot_sum)
    outline, _ = _outline(left_deg, right_deg, height, x_left_toe, base_y, apex_radius)
    return height, outline


def _seed_ellipse(canvas, centre, value, *, seed_px, s, rng, scale=1.0):
    """Fill one seed (length : width = 3 : 2, random orientation) into a canvas drawn ``s`` times larger."""
    ax = (0.5 * seed_px * scale * s, 0.5 * seed_px * scale * s * 2 / 3)
    cv2.ellipse(canvas, (int(round(centre[0] * s)), int(round(centre[1] * s))),
                (max(1, int(round(ax[0]))), max(1, int(round(ax[1])))),
                float(rng.uniform(0, 180)), 0, 360, value, thickness=-1)


def _draw_masks(outline, base_y, rows, cols, seed_px, s, rng, *, ragged, texture, loose_seeds):
    """The pile's cover (1 inside) and glint masks, drawn ``s`` times larger and averaged down to the image.

    Parameters
    ----------
    outline : numpy.ndarray
        The pile outline (:func:`_pile_geometry`).
    base_y : float
        Row of the plate's top edge (px).
    rows, cols : int
        Image size (px).
    seed_px, ragged, texture, loose_seeds
        As :func:`synthetic_pile_image`.
    s : int
        Supersampling factor.
    rng : numpy.random.Generator
        The image's random numbers (drawn in a fixed order).

    Returns
    -------
    tuple of numpy.ndarray
        ``(cover, glints)``, float (rows, cols): the pile's cover fraction and its glints' cover within it.
    """
    big = np.zeros((rows * s, cols * s), np.uint8)
    glint = np.zeros_like(big)
    body = np.vstack([outline, [[outline[-1, 0], base_y + 2], [outline[0, 0], base_y + 2]]])
    cv2.fillPoly(big, [np.round(body * s).astype(np.int32).reshape(-1, 1, 2)], 1)
    draw = dict(seed_px=seed_px, s=s, rng=rng)
    if ragged:
        _draw_ragged_edge(big, outline, base_y, seed_px, rng, draw)
    if texture:
        ys, xs = np.nonzero(big[::4 * s, ::4 * s])
        for i in rng.choice(ys.size, size=min(ys.size, max(1, ys.size // 40)), replace=False):
            _seed_ellipse(glint, (xs[i] * 4, ys[i] * 4), 1, scale=0.5, **draw)
    if loose_seeds:
        _draw_loose_seeds(big, outline, base_y, cols, seed_px, int(loose_seeds), rng, draw)
    cover = cv2.resize(big.astype(np.float32), (cols, rows), interpolation=cv2.INTER_AREA)
    glints = cv2.resize(glint.astype(np.float32), (cols, rows), interpolation=cv2.INTER_AREA) * cover
    return cover, glints


def _draw_ragged_edge(big, outline, base_y, seed_px, rng, draw: dict) -> None:
    """Seeds sticking out of the outline, then seed-sized dents of background just inside it.

    Parameters
    ----------
    big : numpy.ndarray
        The supersampled cover mask (drawn into).
    outline, base_y, seed_px
        As :func:`_draw_masks`.
    rng : numpy.random.Generator
        The image's random numbers.
    draw : dict
        Keyword arguments of :func:`_seed_ellipse` (``seed_px``, ``s``, ``rng``).
    """
    pts, normals = _resample(outline, spacing=0.6 * seed_px)
    for p, n in zip(pts, normals):
        if p[1] > base_y - 0.5 * seed_px:
            continue
        off = rng.uniform(-0.35, 0.35) * seed_px
        _seed_ellipse(big, p + off * n, 1, scale=rng.uniform(0.8, 1.2), **draw)
    # dents: background seeds-sized gaps just inside the edge
    pts, normals = _resample(outline, spacing=1.7 * seed_px)
    for p, n in zip(pts, normals):
        if p[1] > base_y - seed_px:
            continue
        off = rng.uniform(0.1, 0.5) * seed_px
        _seed_ellipse(big, p + off * n, 0, scale=rng.uniform(0.6, 0.9), **draw)


def _draw_loose_seeds(big, outline, base_y, cols, seed_px, loose_seeds: int, rng, draw: dict) -> None:
    """Loose seeds on the plate, alternately left and right of the pile, never touching it.

    Parameters
    ----------
    big : numpy.ndarray
        The supersampled cover mask (drawn into).
    outline, base_y, cols, seed_px
        As :func:`_draw_masks`.
    loose_seeds : int
        How many.
    rng : numpy.random.Generator
        The image's random numbers.
    draw : dict
        Keyword arguments of :func:`_seed_ellipse`.
    """
    toe_l, toe_r = outline[0, 0] - 0.4 * seed_px, outline[-1, 0] + 0.4 * seed_px
    left_room = (0.02 * cols + seed_px, toe_l - 2.5 * seed_px)
    right_room = (toe_r + 2.5 * seed_px, cols - 0.02 * cols - seed_px)
    for i in range(loose_seeds):
        lo, hi = left_room if i % 2 == 0 else right_room
        if hi <= lo:
            continue
        x = rng.uniform(lo, hi)
        _seed_ellipse(big, (x, base_y - 0.3 * seed_px), 1, scale=rng.uniform(0.8, 1.1), **draw)


def _shade(cover, glints, base_y, lighting, pile_gray, background_gray, plate_gray) -> np.ndarray:
    """Gray levels: the dark pile with its glints over the backdrop and plate, times the uneven lighting.

    Parameters
    ----------
    cover, glints : numpy.ndarray
        From :func:`_draw_masks`.
    base_y : float
        Row of the plate's top edge (px).
    lighting, pile_gray, background_gray, plate_gray
        As :func:`synthetic_pile_image`.

    Returns
    -------
    numpy.ndarray
        Float image (rows, cols), 0-255 scale.
    """
    rows, cols = cover.shape
    yy, xx = np.mgrid[0:rows, 0:cols].astype(np.float64)
    backdrop = np.where(yy >= base_y, plate_gray, background_gray)
    plate_bottom = base_y + 0.05 * rows
    backdrop = np.where(yy >= plate_bottom, background_gray * 0.9, backdrop)
    pile = pile_gray + glints * 1.2 * pile_gray
    img = cover * pile + (1 - cover) * backdrop
    if lighting > 0:
        u = xx / (cols - 1)
        r2 = ((xx - cols / 2) / (cols / 2)) ** 2 + ((yy - rows / 2) / (rows / 2)) ** 2
        field_ = 1 - lighting * (0.6 * u + 0.4 * r2 / 2)
        img = img * field_
    return img


def _camera(img, base_y, tilt_deg, blur_sigma, noise_sd, rng) -> tuple[np.ndarray, np.ndarray]:
    """The camera's tilt (the plate line rotates with it), defocus blur and sensor noise.

    Parameters
    ----------
    img : numpy.ndarray
        Float image (rows, cols) from :func:`_shade`.
    base_y : float
        Row of the plate's top edge (px) before the tilt.
    tilt_deg, blur_sigma, noise_sd
        As :func:`synthetic_pile_image`.
    rng : numpy.random.Generator
        The image's random numbers (the noise).

    Returns
    -------
    tuple of numpy.ndarray
        ``(image, plate_line)``: the float image and two (x, y) points on the plate's top edge.
    """
    rows, cols = img.shape
    plate_line = np.array([[0.1 * cols, base_y], [0.9 * cols, base_y]])
    if tilt_deg:
        rot = cv2.getRotationMatrix2D((cols / 2, rows / 2), float(tilt_deg), 1.0)
        img = cv2.warpAffine(img, rot, (cols, rows), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        plate_line = np.hstack([plate_line, np.ones((2, 1))]) @ rot.T
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), sigmaX=float(blur_sigma))
    if noise_sd > 0:
        img = img + rng.normal(0, noise_sd, img.shape)
    return img, plate_line


def _to_uint8(img: np.ndarray, color: bool) -> np.ndarray:
    """Round and clip to 8 bits; ``color``: a BGR image with a warm backdrop.

    Parameters
    ----------
    img : numpy.ndarray
        Float image (rows, cols), 0-255 scale.
    color : bool
        Return (rows, cols, 3) BGR instead of gray.

    Returns
    -------
    numpy.ndarray
        uint8 image.
    """
    img = np.clip(np.round(img), 0, 255).astype(np.uint8)
    if color:
        tint = np.array([0.85, 0.95, 1.05])  # B, G, R: warm backdrop
        img = np.clip(np.round(img[:, :, None] * tint), 0, 255).astype(np.uint8)
    return img
