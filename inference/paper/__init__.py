"""The paper itself: Tao et al. (2023) reproduced from its published tables (``demcal reproduce``).

Modules (import them directly; this package imports nothing on its own):

* :mod:`inference.paper.reproduce` - :func:`~inference.paper.reproduce.reproduce`: the classical pipeline
  on the bundled data, the report, netCDF datasets, plots and ``summary.json``;
* :mod:`inference.paper.bayes` - the Bayesian calibration on the paper's Box-Behnken data beside the RSM
  optimum (the report's Bayesian section, :func:`~inference.paper.bayes.paper_comparison`).
"""
