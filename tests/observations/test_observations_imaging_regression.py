"""measure_repose_image gives the same numbers as before it was split into its steps (issue #11).

EXPECTED below was produced by running this file's ``_summary`` over ``CASES`` with the code of
``jaxdem/imaging.py`` as it was BEFORE the split (commit 8fbda1e, one ~270-line function); it is a
record of that code's results, not of any true angle.  Every field must agree to 1e-9 (relative or
absolute); a deliberate change of the method must regenerate it (``python -m
tests.observations.test_observations_imaging_regression`` prints the table) and say why.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from inference.observations.synthetic import synthetic_pile_image
from jaxdem.measure.image import measure_repose_image

NUISANCES = dict(seed_px=8, ragged=True, apex_radius=30, loose_seeds=6, texture=True,
                 lighting=0.5, noise_sd=8, blur_sigma=1.5)
PILES = Path(__file__).parents[1] / "repose" / "data" / "reduced_piles.npz"


def _photo(left, right, **kw):
    return synthetic_pile_image(left, right, **{**NUISANCES, **kw})


def _cone_mask():
    yy, xx = np.mgrid[0:300, 0:600]
    slope = np.where(xx < 260, (260 - xx) * np.tan(np.radians(28)), (xx - 260) * np.tan(np.radians(35)))
    return (yy <= 250) & (250 - yy <= 120 - slope)


def _shipped_pile_view(pile: int, azimuth: float, slab_width):
    from jaxdem.measure.pile import render_silhouette

    d = np.load(PILES)
    return render_silhouette(d["positions"][pile].astype(float), d["radii"][pile].astype(float),
                             azimuth=azimuth, center=(0.0, 0.0), plate_radius=0.07,
                             slab_width=slab_width).image


def _case(name):
    """(image, keyword arguments) of one regression case."""
    if name == "photo_30_30":
        return _photo(30, 30, seed=0).image, {}
    if name == "photo_22_38":
        return _photo(22, 38, seed=1).image, {}
    if name == "photo_colour_manual_threshold":
        return _photo(33, 27, seed=2, color=True).image, dict(threshold=90, flatten_background=False)
    if name == "photo_tilted_reference_line":
        p = _photo(30, 24, seed=1, tilt_deg=4)
        return p.image, dict(reference_line=p.plate_line, reference_length_mm=p.plate_length_mm)
    if name == "photo_dark_plate_reference_line":
        p = _photo(30, 26, seed=1, plate_gray=45, tilt_deg=3)
        return p.image, dict(reference_line=p.plate_line)
    if name == "photo_options":
        return _photo(35, 20, seed=3).image, dict(fit_band=(0.25, 0.75), blur_sigma=0.0, kernel_size=5,
                                                  mm_per_pixel=0.3, min_flank_points=5)
    if name == "boolean_cone":
        return _cone_mask(), {}
    if name == "bright_float_cone":
        return _cone_mask().astype(float), dict(dark_pile=False)
    if name == "shipped_pile0_whole":
        return _shipped_pile_view(0, 0.0, None), {}
    if name == "shipped_pile1_slab_az45":
        return _shipped_pile_view(1, 45.0, 3e-3), {}
    if name == "shipped_pile1_slab_az120":
        return _shipped_pile_view(1, 120.0, 3e-3), {}
    raise KeyError(name)


CASES = ["photo_30_30", "photo_22_38", "photo_colour_manual_threshold", "photo_tilted_reference_line",
         "photo_dark_plate_reference_line", "photo_options", "boolean_cone", "bright_float_cone",
         "shipped_pile0_whole", "shipped_pile1_slab_az45", "shipped_pile1_slab_az120"]


def _summary(r) -> dict:
    """Every result of one measurement as name -> float (arrays by element, contour and mask by sums)."""
    out = {}
    for key, value in r.as_dict().items():
        if key == "fit_band" or value is None:
            continue
        arr = np.asarray(value, dtype=float).ravel()
        if arr.size == 1:
            out[key] = float(arr[0])
        else:
            out.update({f"{key}[{i}]": float(v) for i, v in enumerate(arr)})
    out["contour_n"] = float(len(r.contour))
    out["contour_sum_x"] = float(r.contour[:, 0].sum())
    out["contour_sum_y"] = float(r.contour[:, 1].sum())
    out["mask_area"] = float(r.mask.sum())
    return out


# produced by the pre-split code of jaxdem/imaging.py (commit 8fbda1e), see the module docstring
EXPECTED = {'photo_30_30': {'left': 30.1513419000304,
                 'right': 29.87664963973867,
                 'mean': 30.013995769884534,
                 'left_se': 0.11829610665280414,
                 'right_se': 0.11121353931095886,
                 'fit_r2_left': 0.9985024917222574,
                 'fit_r2_right': 0.9985616098478755,
                 'fit_r2': 0.9985332623642493,
                 'residual_sd_left': 1.9185447120666503,
                 'residual_sd_right': 1.8915503751039504,
                 'n_left': 283.0,
                 'n_right': 293.0,
                 'threshold': 100.38455726114833,
                 'tilt_deg': 0.0,
                 'height_px': 242.0,
                 'base_width_px': 830.0,
                 'apex[0]': 506.0,
                 'apex[1]': 228.0,
                 'left_line[0]': 145.0,
                 'left_line[1]': 430.5574243068695,
                 'left_line[2]': 427.0,
                 'left_line[3]': 266.74995732307434,
                 'right_line[0]': 568.0,
                 'right_line[1]': 265.12886095046997,
                 'right_line[2]': 860.0,
                 'right_line[3]': 432.8779947757721,
                 'base_line[0]': 85.0,
                 'base_line[1]': 470.0,
                 'base_line[2]': 914.0,
                 'base_line[3]': 470.0,
                 'contour_n': 1825.0,
                 'contour_sum_x': 911341.0,
                 'contour_sum_y': 734382.0,
                 'mask_area': 104486.0},
 'photo_22_38': {'left': 22.007040531482218,
                 'right': 37.89068655912933,
                 'mean': 29.948863545305773,
                 'left_se': 0.08094700249118296,
                 'right_se': 0.19305928531875532,
                 'fit_r2_left': 0.9984987553968551,
                 'fit_r2_right': 0.9976674911066956,
                 'fit_r2': 0.9982356098766698,
                 'residual_sd_left': 1.877930284166336,
                 'residual_sd_right': 2.376566200071573,
                 'n_left': 384.0,
                 'n_right': 192.0,
                 'threshold': 100.4863956805111,
                 'tilt_deg': 0.0,
                 'height_px': 223.0,
                 'base_width_px': 830.0,
                 'apex[0]': 635.0,
                 'apex[1]': 247.0,
                 'left_line[0]': 158.0,
                 'left_line[1]': 435.5702869296074,
                 'left_line[2]': 541.0,
                 'left_line[3]': 280.77349403500557,
                 'right_line[0]': 683.0,
                 'right_line[1]': 283.85727578401566,
                 'right_line[2]': 874.0,
                 'right_line[3]': 432.4968627691269,
                 'base_line[0]': 85.0,
                 'base_line[1]': 470.0,
                 'base_line[2]': 914.0,
                 'base_line[3]': 470.0,
                 'contour_n': 1811.0,
                 'contour_sum_x': 924987.0,
                 'contour_sum_y': 737529.0,
                 'mask_area': 96556.0},
 'photo_colour_manual_threshold': {'left': 33.053599693857365,
                                   'right': 26.727065670182714,
                                   'mean': 29.890332682020038,
                                   'left_se': 0.12602797249952857,
                                   'right_se': 0.0902736586602427,
                                   'fit_r2_left': 0.9985394055693906,
                                   'fit_r2_right': 0.99874302224937,
                                   'fit_r2': 0.998655138865127,
                                   'residual_sd_left': 2.0055741645812986,
                                   'residual_sd_right': 1.9339145259618757,
                                   'n_left': 253.0,
                                   'n_right': 329.0,
                                   'threshold': 90.0,
                                   'tilt_deg': 0.0,
                                   'height_px': 237.0,
                                   'base_width_px': 831.0,
                                   'apex[0]': 445.0,
                                   'apex[1]': 235.0,
                                   'left_line[0]': 131.0,
                                   'left_line[1]': 435.7756671309471,
                                   'left_line[2]': 383.0,
                                   'left_line[3]': 271.7895857691765,
                                   'right_line[0]': 531.0,
                                   'right_line[1]': 270.726493537426,
                                   'right_line[2]': 859.0,
                                   'right_line[3]': 435.8874894976616,
                                   'base_line[0]': 86.0,
                                   'base_line[1]': 472.0,
                                   'base_line[2]': 916.0,
                                   'base_line[3]': 472.0,
                                   'contour_n': 1793.0,
                                   'contour_sum_x': 892913.0,
                                   'contour_sum_y': 723409.0,
                                   'mask_area': 102677.0},
 'photo_tilted_reference_line': {'left': 29.97289594192012,
                                 'right': 23.980903297026313,
                                 'mean': 26.976899619473215,
                                 'left_se': 0.12966886218003548,
                                 'right_se': 0.10625611689996567,
                                 'fit_r2_left': 0.9983752176549714,
                                 'fit_r2_right': 0.9981678356669134,
                                 'fit_r2': 0.9982589794155826,
                                 'residual_sd_left': 1.769564040787777,
                                 'residual_sd_right': 1.9365961429697836,
                                 'n_left': 244.0,
                                 'n_right': 318.0,
                                 'threshold': 103.73709529998438,
                                 'tilt_deg': -4.000000000000002,
                                 'height_px': 208.25818059933152,
                                 'base_width_px': 825.0,
                                 'mm_per_pixel': 0.25,
                                 'apex[0]': 454.3062090521225,
                                 'apex[1]': 262.9785877771968,
                                 'left_line[0]': 143.42946937173167,
                                 'left_line[1]': 461.96428312320455,
                                 'left_line[2]': 382.7629987614965,
                                 'left_line[3]': 300.6964544162686,
                                 'right_line[0]': 525.3916076413168,
                                 'right_line[1]': 290.3916439185526,
                                 'right_line[2]': 856.598804429845,
                                 'right_line[3]': 410.81620457482063,
                                 'base_line[0]': 98.72757078144583,
                                 'base_line[1]': 496.46994057371836,
                                 'base_line[2]': 920.720348195541,
                                 'base_line[3]': 438.9906062085591,
                                 'height_mm': 52.06454514983288,
                                 'base_width_mm': 206.25,
                                 'contour_n': 1765.0,
                                 'contour_sum_x': 890102.0,
                                 'contour_sum_y': 724068.0,
                                 'mask_area': 89425.0},
 'photo_dark_plate_reference_line': {'left': 29.948200565260635,
                                     'right': 25.927970082773765,
                                     'mean': 27.9380853240172,
                                     'left_se': 0.11052299414828103,
                                     'right_se': 0.1019867013587009,
                                     'fit_r2_left': 0.9986796394370595,
                                     'fit_r2_right': 0.9985603425437107,
                                     'fit_r2': 0.9986157172348384,
                                     'residual_sd_left': 1.7631371860478275,
                                     'residual_sd_right': 1.75543061405408,
                                     'n_left': 263.0,
                                     'n_right': 315.0,
                                     'threshold': 104.21887814454976,
                                     'tilt_deg': -2.999999999999999,
                                     'height_px': 222.0745100131985,
                                     'base_width_px': 828.0,
                                     'apex[0]': 460.2756693081211,
                                     'apex[1]': 248.9855527837449,
                                     'left_line[0]': 141.6188281996915,
                                     'left_line[1]': 454.9599495729541,
                                     'left_line[2]': 402.1389826617527,
                                     'left_line[3]': 286.1108448706108,
                                     'right_line[0]': 535.9728148222981,
                                     'right_line[1]': 279.4312601226016,
                                     'right_line[2]': 857.5320790744802,
                                     'right_line[3]': 415.44823520442134,
                                     'base_line[0]': 95.359813260421,
                                     'base_line[1]': 489.4368477233471,
                                     'base_line[2]': 921.2264385024537,
                                     'base_line[3]': 446.15501191043256,
                                     'contour_n': 1774.0,
                                     'contour_sum_x': 892942.0,
                                     'contour_sum_y': 722128.0,
                                     'mask_area': 93949.0},
 'photo_options': {'left': 35.042602900516,
                   'right': 19.988564788150295,
                   'mean': 27.51558384433315,
                   'left_se': 0.26730668110766787,
                   'right_se': 0.11548569197195536,
                   'fit_r2_left': 0.9962629991980155,
                   'fit_r2_right': 0.9977334378896611,
                   'fit_r2': 0.9971822383504264,
                   'residual_sd_left': 2.2336572682142255,
                   'residual_sd_right': 1.3754845674455165,
                   'n_left': 147.0,
                   'n_right': 270.0,
                   'threshold': 100.23027097549367,
                   'tilt_deg': 0.0,
                   'height_px': 202.0,
                   'base_width_px': 828.0,
                   'mm_per_pixel': 0.3,
                   'apex[0]': 373.0,
                   'apex[1]': 270.0,
                   'left_line[0]': 144.0,
                   'left_line[1]': 422.9375858306885,
                   'left_line[2]': 290.0,
                   'left_line[3]': 320.54541516304016,
                   'right_line[0]': 515.0,
                   'right_line[1]': 320.3208469450474,
                   'right_line[2]': 784.0,
                   'right_line[3]': 418.16804456710815,
                   'base_line[0]': 86.0,
                   'base_line[1]': 471.0,
                   'base_line[2]': 913.0,
                   'base_line[3]': 471.0,
                   'height_mm': 60.599999999999994,
                   'base_width_mm': 248.39999999999998,
                   'contour_n': 1802.0,
                   'contour_sum_x': 883553.0,
                   'contour_sum_y': 744963.0,
                   'mask_area': 87078.0},
 'boolean_cone': {'left': 27.995172902534264,
                  'right': 34.99246209566017,
                  'mean': 31.49381749909722,
                  'left_se': 0.02263431394804227,
                  'right_se': 0.029352428044509053,
                  'fit_r2_left': 0.9998582934378617,
                  'fit_r2_right': 0.999859694221494,
                  'fit_r2': 0.999858898140299,
                  'residual_sd_left': 0.37222903659939766,
                  'residual_sd_right': 0.37069259426593776,
                  'n_left': 158.0,
                  'n_right': 120.0,
                  'threshold': float('nan'),
                  'tilt_deg': 0.0,
                  'height_px': 120.0,
                  'base_width_px': 397.0,
                  'apex[0]': 260.0,
                  'apex[1]': 130.0,
                  'left_line[0]': 69.0,
                  'left_line[1]': 232.0471666455269,
                  'left_line[2]': 226.0,
                  'left_line[3]': 148.5857516527176,
                  'right_line[0]': 286.0,
                  'right_line[1]': 148.74930715560913,
                  'right_line[2]': 405.0,
                  'right_line[3]': 232.05067467689514,
                  'base_line[0]': 35.0,
                  'base_line[1]': 250.0,
                  'base_line[2]': 431.0,
                  'base_line[3]': 250.0,
                  'contour_n': 792.0,
                  'contour_sum_x': 184536.0,
                  'contour_sum_y': 174380.0,
                  'mask_area': 24017.0},
 'bright_float_cone': {'left': 27.995172902534264,
                       'right': 34.99246209566017,
                       'mean': 31.49381749909722,
                       'left_se': 0.02263431394804227,
                       'right_se': 0.029352428044509053,
                       'fit_r2_left': 0.9998582934378617,
                       'fit_r2_right': 0.999859694221494,
                       'fit_r2': 0.999858898140299,
                       'residual_sd_left': 0.37222903659939766,
                       'residual_sd_right': 0.37069259426593776,
                       'n_left': 158.0,
                       'n_right': 120.0,
                       'threshold': 0.45294117647058835,
                       'tilt_deg': 0.0,
                       'height_px': 119.0,
                       'base_width_px': 392.0,
                       'apex[0]': 260.0,
                       'apex[1]': 131.0,
                       'left_line[0]': 69.0,
                       'left_line[1]': 232.0471666455269,
                       'left_line[2]': 226.0,
                       'left_line[3]': 148.5857516527176,
                       'right_line[0]': 286.0,
                       'right_line[1]': 148.74930715560913,
                       'right_line[2]': 405.0,
                       'right_line[3]': 232.05067467689514,
                       'base_line[0]': 38.0,
                       'base_line[1]': 250.0,
                       'base_line[2]': 429.0,
                       'base_line[3]': 250.0,
                       'contour_n': 782.0,
                       'contour_sum_x': 182597.0,
                       'contour_sum_y': 171882.0,
                       'mask_area': 24008.0},
 'shipped_pile0_whole': {'left': 21.67143762148426,
                         'right': 21.67153937491965,
                         'mean': 21.671488498201953,
                         'left_se': 1.8638711923418072,
                         'right_se': 1.6111782092833482,
                         'fit_r2_left': 0.9101180891079658,
                         'fit_r2_right': 0.9504871609256429,
                         'fit_r2': 0.9294614228896523,
                         'residual_sd_left': 5.47017390525341,
                         'residual_sd_right': 5.612719880059361,
                         'n_left': 173.0,
                         'n_right': 170.0,
                         'threshold': 139.34314007893906,
                         'tilt_deg': 0.0,
                         'height_px': 106.0,
                         'base_width_px': 430.0,
                         'apex[0]': 252.0,
                         'apex[1]': 51.0,
                         'left_line[0]': 52.0,
                         'left_line[1]': 136.47447991371155,
                         'left_line[2]': 224.0,
                         'left_line[3]': 68.12666893005371,
                         'right_line[0]': 309.0,
                         'right_line[1]': 70.66902515292168,
                         'right_line[2]': 478.0,
                         'right_line[3]': 137.82507067918777,
                         'base_line[0]': 51.0,
                         'base_line[1]': 157.0,
                         'base_line[2]': 480.0,
                         'base_line[3]': 157.0,
                         'contour_n': 1012.0,
                         'contour_sum_x': 262954.0,
                         'contour_sum_y': 124334.0,
                         'mask_area': 26608.0},
 'shipped_pile1_slab_az45': {'left': 20.356039136415692,
                             'right': 22.661187207880637,
                             'mean': 21.508613172148166,
                             'left_se': 3.0706838549507602,
                             'right_se': 2.2248084251352345,
                             'fit_r2_left': 0.7959886683163315,
                             'fit_r2_right': 0.881853503531243,
                             'fit_r2': 0.8346549135975871,
                             'residual_sd_left': 8.298356458497047,
                             'residual_sd_right': 4.378226994377375,
                             'n_left': 143.0,
                             'n_right': 114.0,
                             'threshold': 140.26471161558302,
                             'tilt_deg': 0.0,
                             'height_px': 101.0,
                             'base_width_px': 466.0,
                             'apex[0]': 307.0,
                             'apex[1]': 51.0,
                             'left_line[0]': 72.0,
                             'left_line[1]': 139.39861011505127,
                             'left_line[2]': 214.0,
                             'left_line[3]': 86.71326804161072,
                             'right_line[0]': 389.0,
                             'right_line[1]': 81.20124849677086,
                             'right_line[2]': 516.0,
                             'right_line[3]': 134.22544276714325,
                             'base_line[0]': 51.0,
                             'base_line[1]': 152.0,
                             'base_line[2]': 516.0,
                             'base_line[3]': 152.0,
                             'contour_n': 1225.0,
                             'contour_sum_x': 354999.0,
                             'contour_sum_y': 145686.0,
                             'mask_area': 25505.0},
 'shipped_pile1_slab_az120': {'left': 32.54052639412143,
                              'right': 22.173354223177554,
                              'mean': 27.35694030864949,
                              'left_se': 5.269226514170563,
                              'right_se': 1.3423122581888243,
                              'fit_r2_left': 0.7887430925080161,
                              'fit_r2_right': 0.9318542780533827,
                              'fit_r2': 0.8640571390138805,
                              'residual_sd_left': 8.187812673568725,
                              'residual_sd_right': 4.906966363549232,
                              'n_left': 108.0,
                              'n_right': 153.0,
                              'threshold': 140.26470861305117,
                              'tilt_deg': 0.0,
                              'height_px': 102.0,
                              'base_width_px': 369.0,
                              'apex[0]': 241.0,
                              'apex[1]': 45.0,
                              'left_line[0]': 80.0,
                              'left_line[1]': 126.7105598449707,
                              'left_line[2]': 187.0,
                              'left_line[3]': 58.437594175338745,
                              'right_line[0]': 295.0,
                              'right_line[1]': 61.92815810441971,
                              'right_line[2]': 447.0,
                              'right_line[3]': 123.8757637143135,
                              'base_line[0]': 79.0,
                              'base_line[1]': 146.0,
                              'base_line[2]': 447.0,
                              'base_line[3]': 146.0,
                              'contour_n': 992.0,
                              'contour_sum_x': 258548.0,
                              'contour_sum_y': 109205.0,
                              'mask_area': 23017.0}}


@pytest.mark.parametrize("name", CASES)
def test_same_results_as_before_the_split(name):
    image, kwargs = _case(name)
    got = _summary(measure_repose_image(image, **kwargs))
    want = EXPECTED[name]
    assert set(got) == set(want)
    for key, value in want.items():
        if np.isnan(value):
            assert np.isnan(got[key]), key
        else:
            assert got[key] == pytest.approx(value, rel=1e-9, abs=1e-9), key


if __name__ == "__main__":  # print the table of EXPECTED from the current code
    import pprint

    pprint.pprint({name: _summary(measure_repose_image(*_case(name)[:1], **_case(name)[1])) for name in CASES},
                  width=110, sort_dicts=False)
