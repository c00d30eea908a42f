"""Accuracy of measure_repose_image on synthetic photos (not a test; run it to reproduce docs/observations.md).

    python tests/observations/accuracy_study.py [--seeds 10] [--seed-px 8 12 16]

Prints, per seed size, the bias, sd and largest error of single flank angles over 10 angle pairs
from 15 to 45 deg and the given number of random photos each, with every nuisance of a real photo,
and the mean fit standard error (left_se/right_se) for comparison with the sd.
"""
import argparse
import time

import numpy as np

from inference.observations.synthetic import synthetic_pile_image
from jaxdem.measure.image import measure_repose_image

ANGLES = [(15, 15), (20, 20), (25.34, 25.34), (30, 30), (35, 35), (40, 40), (45, 45), (15, 45), (45, 15), (22, 38)]
NUISANCES = dict(ragged=True, apex_radius=30, loose_seeds=6, texture=True, lighting=0.5, noise_sd=8, blur_sigma=1.5)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--seed-px", type=float, nargs="+", default=[8, 12, 16])
    args = ap.parse_args()
    t0 = time.time()
    clean = []
    for left, right in ANGLES:
        r = measure_repose_image(synthetic_pile_image(left, right, ragged=False, texture=False).image)
        clean += [r.left - left, r.right - right]
    print(f"clean piles: largest flank error {np.max(np.abs(clean)):.3f} deg")
    for spx in args.seed_px:
        errs, ses = [], []
        for left, right in ANGLES:
            for seed in range(args.seeds):
                pile = synthetic_pile_image(left, right, seed=seed, seed_px=spx, **NUISANCES)
                r = measure_repose_image(pile.image)
                errs += [r.left - left, r.right - right]
                ses += [r.left_se, r.right_se]
        e = np.array(errs)
        print(f"seed {spx:4.0f} px: {e.size} flanks, bias {e.mean():+.3f}, sd {e.std(ddof=1):.3f}, "
              f"max |err| {np.abs(e).max():.3f}, share > 0.5 deg {np.mean(np.abs(e) > 0.5):.3f}, "
              f"mean fit se {np.mean(ses):.3f} (deg)")
    print(f"{time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
