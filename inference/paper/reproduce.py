"""Reproduce the classical analysis of Tao et al. (2023) from its published input tables.

``reproduce(out_dir, seed=0)`` runs the whole pipeline on the bundled data
(:mod:`surrogate.paper_data`): Plackett-Burman screening (Table 3), the steepest-ascent
relative errors (Table 4), the Box-Behnken quadratic response surface (Table 6, Eq. 6, fit
statistics, canonical analysis) and the target optimisation at the measured repose angle
25.34 deg with its solution set.  It writes into ``out_dir``:

* ``report.md``: every reproduced number beside the paper's printed value and the difference,
  and a section naming each place where the paper is inconsistent;
* netCDF datasets (``pb_runs.nc``, ``pb_effects.nc``, ``ascent.nc``, ``bbd_runs.nc``,
  ``rsm_fit.nc``, ``solution_set.nc``);
* PNG plots (``pb_pareto.png``, ``response_surfaces.png`` as the paper's Fig. 8,
  ``predicted_vs_actual.png``, ``solution_set.png``);
* ``summary.json``: the headline numbers, machine-readable.

The paper's *published outputs* (``PAPER``, :mod:`inference.paper.published`) are reference values
for the comparison only; every reproduced number is computed from the input tables.  The steps live in
:mod:`inference.paper.pipeline` (computing and comparing) and :mod:`inference.paper.report` (writing);
this module re-exports their public names.

Extension point: ``reproduce(..., bayesian_section=f)`` (or :func:`write_report`) appends a
section "Bayesian calibration" produced by ``f(result, out_dir) -> str`` (Markdown; put under
``## Bayesian calibration`` unless it starts with its own heading), e.g.
``lambda res, out: inference.paper.bayes.paper_comparison(out, seed=res.seed,
optimum=res.optimum.best, paper_optimum=...)``; without it the report carries a placeholder
line.  Further sections can be passed as ``extra_sections=[(title, f), ...]``.
"""
from __future__ import annotations

from typing import Callable, Sequence

from .pipeline import ReproductionResult, run_pipeline
from .published import MEASURED_REPOSE_ANGLE, PAPER
from .report import BAYESIAN_SECTION_TITLE, write_report

__all__ = ["PAPER", "MEASURED_REPOSE_ANGLE", "ReproductionResult", "run_pipeline", "write_report", "reproduce",
           "BAYESIAN_SECTION_TITLE"]


def reproduce(out_dir="reproduce_out", *, seed: int = 0, plots: bool = True, bayesian_section: Callable | None = None,
              extra_sections: Sequence = (), n_starts: int = 50, n_iso: int = 2000) -> ReproductionResult:
    """Run :func:`run_pipeline` and :func:`write_report`.

    Parameters
    ----------
    out_dir : str or Path
        The output folder.
    seed, n_starts, n_iso
        Passed to :func:`run_pipeline` (the optimiser's seed and starts, the iso-surface sample size).
    plots, bayesian_section, extra_sections
        Passed to :func:`write_report`.

    Returns
    -------
    ReproductionResult
        The result; ``.files`` lists what was written.
    """
    res = run_pipeline(seed=seed, n_starts=n_starts, n_iso=n_iso)
    write_report(res, out_dir, plots=plots, bayesian_section=bayesian_section, extra_sections=extra_sections)
    return res
