"""The virtual calibration lab: a hidden truth simulated with jaxdem (or LIGGGHTS, :func:`.lab.lab_runner`), and
the two calibration procedures (the paper's classical one and the Bayesian one with active acquisition) driven
by the same jaxdem DEM.

* :mod:`.lab`: the truth theta*, the "lab" measurement (whole-pile silhouette angle and settled bulk
  density over independent packings), the settled bulk density of a pile, and :class:`DemRunner`, the
  one door to the DEM: every run goes through a resumable campaign store
  (:func:`jaxdem.campaigns.run.run_campaign` of ``"lifted_cylinder"``), one store per stage.
* :mod:`.classical`: Plackett-Burman screening -> steepest ascent -> Box-Behnken -> quadratic RSM ->
  target optimisation -> verification, every stage a Dataset (Tao et al. 2023, automated).
* :mod:`.bayesian`: space-filling start, GP, emcee posterior, active acquisition
  (:func:`inference.calibration.active.sequential_calibration`) with the DEM in the loop, final
  posteriors on the angle alone and on angle + bulk density (:mod:`.joint`), posterior predictive check.
* :mod:`.discrepancy`: the model-discrepancy term of a lab simulated by another code (``--lab-engine
  liggghts``): its form (a bias on each observed mean, marginalised analytically) and the rule that sets its
  s.d. from the twin's measured jaxdem-LIGGGHTS differences.
* :mod:`.plots`: corner plot with the truth, the RSM optimum and its solution set.
"""
from .lab import (BAYES_FACTORS, DemRunner, StageSeeds, Truth, draw_truths, lab_observation, pb_centre,
                  pb_factors, paper_optimum, settled_bulk_density, stage_observables)

__all__ = ["BAYES_FACTORS", "DemRunner", "StageSeeds", "Truth", "draw_truths", "lab_observation", "pb_centre",
           "pb_factors", "paper_optimum", "settled_bulk_density", "stage_observables"]
