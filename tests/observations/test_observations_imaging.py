"""jaxdem.measure.image.measure_repose_image on synthetic photos with known flank angles."""
import dataclasses

import cv2
import numpy as np
import pytest

from inference.observations.synthetic import synthetic_pile_image
from jaxdem.measure.image import ImageReposeAngle, measure_repose_image

ANGLES = [(15, 15), (20, 20), (25.34, 25.34), (30, 30), (35, 35), (40, 40), (45, 45),
          (15, 45), (45, 15), (22, 38)]


@pytest.mark.parametrize("left,right", ANGLES)
@pytest.mark.parametrize("seed", [0, 1])
def test_each_flank_within_half_degree_with_all_nuisances(left, right, seed, nuisances):
    """Uneven lighting, noise, blur, ragged seed edge, rounded apex, texture, loose seeds."""
    pile = synthetic_pile_image(left, right, seed=seed, **nuisances)
    r = measure_repose_image(pile.image)
    assert abs(r.left - left) < 0.5, (r.left, left)
    assert abs(r.right - right) < 0.5, (r.right, right)
    assert r.mean == pytest.approx(0.5 * (r.left + r.right))
    assert r.fit_r2 > 0.99 and 0 < r.fit_r2_left <= 1 and 0 < r.fit_r2_right <= 1


def test_clean_pile_is_measured_to_a_tenth_of_a_degree(clean_pile):
    r = measure_repose_image(clean_pile.image)
    assert r.left == pytest.approx(30.0, abs=0.1)
    assert r.right == pytest.approx(25.0, abs=0.1)
    assert r.fit_r2 > 0.999
    assert r.height_px == pytest.approx(clean_pile.height_px, abs=2)


def test_ragged_edge_is_unbiased_over_many_photos(nuisances):
    """A coarser seed edge (12 px) scatters single flanks more, but not their mean."""
    errs = []
    for seed in range(6):
        pile = synthetic_pile_image(28, 33, seed=seed, **{**nuisances, "seed_px": 12})
        r = measure_repose_image(pile.image)
        errs += [r.left - 28, r.right - 33]
    assert abs(np.mean(errs)) < 0.2
    assert np.max(np.abs(errs)) < 1.0


def test_loose_seeds_are_not_the_pile(nuisances):
    pile = synthetic_pile_image(30, seed=3, **{**nuisances, "loose_seeds": 12})
    r = measure_repose_image(pile.image)
    # the pile's width along the base is the cone's, not stretched to the loose seeds
    true_width = 2 * pile.height_px / np.tan(np.radians(30))
    assert r.base_width_px == pytest.approx(true_width, rel=0.04)
    n_lab, _ = cv2.connectedComponents(r.mask.astype(np.uint8))
    assert n_lab == 2  # background + one pile


def test_colour_image_and_manual_threshold(nuisances):
    pile = synthetic_pile_image(33, 27, seed=2, color=True, **nuisances)
    assert pile.image.ndim == 3
    r_otsu = measure_repose_image(pile.image)
    r_manual = measure_repose_image(pile.image, threshold=90, flatten_background=False)
    for r in (r_otsu, r_manual):
        assert abs(r.left - 33) < 0.5 and abs(r.right - 27) < 0.5
    assert r_manual.threshold == 90
    assert 40 < r_otsu.threshold < 200


def test_reference_line_corrects_tilt_and_gives_scale(nuisances):
    pile = synthetic_pile_image(30, 24, seed=1, tilt_deg=4, **nuisances)
    tilted = measure_repose_image(pile.image)
    assert abs(tilted.left - 34) < 0.6 and abs(tilted.right - 20) < 0.6  # the camera tilt adds/subtracts
    r = measure_repose_image(pile.image, reference_line=pile.plate_line, reference_length_mm=pile.plate_length_mm)
    assert abs(r.left - 30) < 0.5 and abs(r.right - 24) < 0.5
    assert r.tilt_deg == pytest.approx(-4, abs=1e-6)
    assert r.mm_per_pixel == pytest.approx(pile.mm_per_pixel, rel=1e-9)
    assert r.height_mm == pytest.approx(pile.height_px * pile.mm_per_pixel, rel=0.03)


def test_mm_per_pixel_scales_lengths_only(clean_pile):
    a = measure_repose_image(clean_pile.image)
    b = measure_repose_image(clean_pile.image, mm_per_pixel=0.5)
    assert a.height_mm is None and b.height_mm == pytest.approx(0.5 * b.height_px)
    assert b.left == a.left and b.right == a.right


def test_boolean_silhouette_and_bright_float_silhouette():
    """What jaxdem renders of a simulated pile: a mask, or 1.0 on 0.0."""
    rows, cols = 300, 600
    yy, xx = np.mgrid[0:rows, 0:cols]
    base, apex_x, h = 250, 260, 120
    mask = (yy <= base) & (base - yy <= h - np.where(xx < apex_x, (apex_x - xx) * np.tan(np.radians(28)),
                                                    (xx - apex_x) * np.tan(np.radians(35))))
    r = measure_repose_image(mask)
    assert r.left == pytest.approx(28, abs=0.2) and r.right == pytest.approx(35, abs=0.2)
    assert np.isnan(r.threshold)
    r2 = measure_repose_image(mask.astype(float), dark_pile=False)
    assert r2.left == pytest.approx(r.left, abs=0.1) and r2.right == pytest.approx(r.right, abs=0.1)


def test_result_is_frozen_and_serialisable(clean_pile):
    r = measure_repose_image(clean_pile.image)
    assert isinstance(r, ImageReposeAngle)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.left = 1.0
    d = r.as_dict()
    assert {"left", "right", "mean", "fit_r2", "fit_r2_left", "fit_r2_right", "left_line"} <= set(d)
    assert "contour" not in d and "mask" not in d
    assert r.contour.shape[1] == 2 and r.left_line.shape == (2, 2) and r.mask.shape == clean_pile.image.shape
    # the fitted segments lie on the pile's left and right of the apex
    assert r.left_line[:, 0].max() <= r.apex[0] <= r.right_line[:, 0].min()


# ----------------------------------------------------------------------------- errors


def test_no_pile_uniform_image():
    with pytest.raises(ValueError, match="no pile"):
        measure_repose_image(np.full((200, 300), 180, np.uint8))


def test_no_pile_only_specks():
    rng = np.random.default_rng(0)
    img = np.full((200, 300), 200, np.uint8)
    img[rng.integers(0, 200, 30), rng.integers(0, 300, 30)] = 20
    with pytest.raises(ValueError, match="no pile"):
        measure_repose_image(img)


@pytest.mark.parametrize("side", ["left", "right", "top"])
def test_pile_touching_border(clean_pile, side):
    img = clean_pile.image
    rows, cols = img.shape
    if side == "left":
        img = img[:, int(0.3 * cols):]
    elif side == "right":
        img = img[:, : int(0.7 * cols)]
    else:
        img = img[int(0.6 * rows):, :]
    with pytest.raises(ValueError, match=f"touches the .*{side}.* border"):
        measure_repose_image(img)


def test_wrong_polarity_is_a_border_error_with_a_hint(clean_pile):
    with pytest.raises(ValueError, match="dark_pile"):
        measure_repose_image(clean_pile.image, dark_pile=False)


def test_flat_blob_has_no_flanks():
    img = np.full((200, 300), 220, np.uint8)
    img[150:160, 50:250] = 30  # a flat strip, no slopes
    with pytest.raises(ValueError, match="flank"):
        measure_repose_image(img)


@pytest.mark.parametrize("kw,match", [
    (dict(fit_band=(0.8, 0.2)), "fit_band"),
    (dict(mm_per_pixel=-1), "mm_per_pixel"),
    (dict(blur_sigma=-1), "blur_sigma"),
    (dict(kernel_size=0), "kernel_size"),
    (dict(reference_length_mm=100), "reference_line"),
    (dict(reference_line=((0, 0), (0.5, 0))), "too close"),
    (dict(reference_line=((0, 0), (10, 20))), "tilted"),
    (dict(threshold=float("nan")), "threshold"),
])
def test_bad_arguments(clean_pile, kw, match):
    with pytest.raises(ValueError, match=match):
        measure_repose_image(clean_pile.image, **kw)


@pytest.mark.parametrize("img,match", [
    (np.zeros((8, 8), np.uint8), "too small"),
    (np.zeros((50, 50, 2), np.uint8), "channels"),
    (np.full((50, 50), np.nan), "NaN"),
])
def test_bad_images(img, match):
    with pytest.raises(ValueError, match=match):
        measure_repose_image(img)


@pytest.mark.parametrize("tilt", [0.0, 3.0])
def test_dark_plate_needs_the_reference_line(nuisances, tilt):
    """A dark steel plate merges with the pile; the plate edge as reference line separates them."""
    pile = synthetic_pile_image(30, 26, seed=1, plate_gray=45, tilt_deg=tilt, **nuisances)
    with pytest.raises(ValueError, match="reference_line"):
        measure_repose_image(pile.image)
    r = measure_repose_image(pile.image, reference_line=pile.plate_line)
    assert abs(r.left - 30) < 0.5 and abs(r.right - 26) < 0.5


def test_silhouette_standing_on_the_bottom_row_is_allowed():
    rows, cols = 200, 400
    yy, xx = np.mgrid[0:rows, 0:cols]
    mask = (rows - 1 - yy) <= 90 - np.abs(xx - 200) * np.tan(np.radians(30))
    r = measure_repose_image(mask)
    assert r.left == pytest.approx(30, abs=0.2) and r.right == pytest.approx(30, abs=0.2)


def test_fit_standard_error_matches_the_scatter(nuisances):
    """left_se/right_se (edge correlation included) predict the actual spread over photos."""
    errs, ses = [], []
    for seed in range(8):
        pile = synthetic_pile_image(30, 30, seed=seed, **{**nuisances, "seed_px": 12})
        r = measure_repose_image(pile.image)
        errs += [r.left - 30, r.right - 30]
        ses += [r.left_se, r.right_se]
    rms = float(np.sqrt(np.mean(np.square(errs))))
    assert 0.5 < rms / float(np.mean(ses)) < 2.0


@pytest.mark.parametrize("left,right,radius", [(30, 30, 120), (45, 20, 120), (15, 15, 200)])
def test_strongly_rounded_apex_is_excluded(left, right, radius):
    """Rounding down to about a quarter of the cone height does not bend the fitted flanks."""
    pile = synthetic_pile_image(left, right, apex_radius=radius, ragged=False, texture=False,
                                noise_sd=4, blur_sigma=1)
    r = measure_repose_image(pile.image)
    assert abs(r.left - left) < 0.1 and abs(r.right - right) < 0.1
    # the apex really is rounded off: the arc's centre lies R / sin(half apex angle) down the bisector
    tl, tr = np.radians(left), np.radians(right)
    half = 0.5 * (np.pi - tl - tr)
    bisector = np.array([np.cos(tr) - np.cos(tl), np.sin(tl) + np.sin(tr)])
    drop = radius / np.sin(half) * bisector[1] / np.linalg.norm(bisector) - radius
    assert r.height_px == pytest.approx(pile.height_px - drop, abs=2.5)
