"""Observed data from the lab: repose angle from photos, physical-property measurements.

- :func:`paper_observations`, :func:`observations_from_csv`: the observation
  Dataset the calibration reads (see :mod:`inference.observations.dataset` for
  the variable names and units).
- :mod:`inference.observations.properties`: Eq. 1-5 of Tao et al. (2023) on
  arrays of repeated measurements.
- :func:`measure_photo`, :func:`measure_photos`: repose angle of photographed
  piles (the routine itself is :func:`jaxdem.measure.image.measure_repose_image`,
  shared with the simulated piles).
- :func:`synthetic_pile_image`: test photos with known flank angles.
"""
from jaxdem.measure.image import ImageReposeAngle, measure_repose_image

from .dataset import (
    QUANTITIES,
    observations_from_csv,
    observations_from_table,
    observations_table,
    paper_observations,
    with_repose_angle,
)
from .photo import (
    PhotoBatch,
    PhotoError,
    PhotoMeasurement,
    draw_overlay,
    measure_photo,
    measure_photos,
    read_image,
    save_overlay,
)
from .properties import (
    Summary,
    elastic_modulus,
    equivalent_sphere_diameter,
    friction_from_tilt,
    moisture_content_dry_basis,
    poisson_ratio,
    seed_mass,
    seed_volume,
    shear_modulus,
    summarize,
)
from .synthetic import SyntheticPile, synthetic_pile_image

__all__ = [
    "ImageReposeAngle", "measure_repose_image",
    "QUANTITIES", "observations_from_csv", "observations_from_table", "observations_table",
    "paper_observations", "with_repose_angle",
    "PhotoBatch", "PhotoError", "PhotoMeasurement", "draw_overlay", "measure_photo", "measure_photos",
    "read_image", "save_overlay",
    "Summary", "summarize", "elastic_modulus", "equivalent_sphere_diameter", "friction_from_tilt",
    "moisture_content_dry_basis", "poisson_ratio", "seed_mass", "seed_volume", "shear_modulus",
    "SyntheticPile", "synthetic_pile_image",
]
