"""Measuring piles: :mod:`jaxdem.measure.pile` (geometric, image and silhouette repose angles of sphere piles
on a plate), :mod:`jaxdem.measure.image` (the photo routine: repose angle of a side-view image, OpenCV),
:mod:`jaxdem.measure.pilefiles` (piles exported by LIGGGHTS or EDEM)."""
