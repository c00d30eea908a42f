"""The paper itself: Tao et al. (2023) reproduced from its published tables (``demcal reproduce``).

Modules (import them directly; this package imports nothing on its own):

* :mod:`inference.paper.published` - the measured repose angle and the paper's printed outputs (``PAPER``);
* :mod:`inference.paper.pipeline` - the classical pipeline on the bundled input tables and the comparison
  of every reproduced number with the printed one;
* :mod:`inference.paper.report` - ``report.md``, netCDF datasets, plots, ``summary.json``;
* :mod:`inference.paper.reproduce` - :func:`~inference.paper.reproduce.reproduce`, both steps in one call
  (re-exports the public names of the three modules above);
* :mod:`inference.paper.bayes` - the Bayesian calibration on the paper's Box-Behnken data beside the RSM
  optimum (the report's Bayesian section, :func:`~inference.paper.bayes.paper_comparison`).
"""
