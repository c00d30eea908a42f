"""Calibrating a seed with the DEM in the loop (``demcal fit``): a lab (:mod:`.lab`), the observables
(:mod:`.observables`), one correlated likelihood over them (:mod:`.likelihood`), the loop (:mod:`.loop`) over a
resumable campaign store (:mod:`.simulator`), and what it leaves on disk (:mod:`.report`, :mod:`.plots`).
docs/inference.md, "Calibrating your seed"."""
from .lab import Lab, lab_from_values, read_lab
from .likelihood import CorrelatedGaussianLikelihood, estimated_sd_factor, pile_correlation
from .loop import FINAL_SAMPLER, LOOP_SAMPLER, FitMismatch, FitResult, FitSettings, run_fit
from .observables import OBSERVABLES, check_observables, default_observables
from .report import summary, write_outputs
from .simulator import CampaignSimulator

__all__ = ["Lab", "lab_from_values", "read_lab", "CorrelatedGaussianLikelihood", "estimated_sd_factor",
           "pile_correlation", "FINAL_SAMPLER", "LOOP_SAMPLER", "FitMismatch", "FitResult", "FitSettings", "run_fit",
           "OBSERVABLES", "check_observables", "default_observables", "summary", "write_outputs",
           "CampaignSimulator"]
