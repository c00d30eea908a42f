"""Shared fixtures: synthetic photos of piles with known flank angles (no measuring code used)."""
from __future__ import annotations

import cv2
import pytest

from inference.observations.synthetic import synthetic_pile_image

# every nuisance of a real photo at once (seed size about 1 % of the pile base)
NUISANCES = dict(seed_px=8, ragged=True, apex_radius=30, loose_seeds=6, texture=True,
                 lighting=0.5, noise_sd=8, blur_sigma=1.5)


@pytest.fixture(scope="session")
def nuisances():
    """Generator arguments for a photo with every nuisance (a copy per use)."""
    return dict(NUISANCES)


@pytest.fixture
def write_photo(tmp_path):
    """write_photo(name, left, right, **kw) -> (path, SyntheticPile): a PNG photo in tmp_path."""

    def _write(name="pile.png", left=30.0, right=None, **kw):
        pile = synthetic_pile_image(left, right, **{**NUISANCES, **kw})
        path = tmp_path / name
        assert cv2.imwrite(str(path), pile.image)
        return path, pile

    return _write


@pytest.fixture(scope="session")
def clean_pile():
    """A sharp, even, noise-free pile (30 deg left, 25 deg right)."""
    return synthetic_pile_image(30.0, 25.0, ragged=False, texture=False, seed=0)
