"""What the study scripts share: sample statistics of per-pile values, and loading a study script as a module
(for the tests, and for a notebook), and the options every resumable study takes."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np

STUDIES = Path(__file__).resolve().parent


def sample_stats(x) -> dict:
    """n, mean, sample s.d. (ddof 1) and standard error of the finite values of ``x`` (NaN where undefined)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    n = int(len(x))
    sd = float(np.std(x, ddof=1)) if n > 1 else float("nan")
    return {"n": n, "mean": float(np.mean(x)) if n else float("nan"), "sd": sd,
            "se": sd / float(np.sqrt(n)) if n else float("nan")}


def load_study(name: str):
    """The study script ``studies/<name>.py`` as a module, registered in ``sys.modules`` under ``name`` (its
    dataclasses look their module up there)."""
    spec = importlib.util.spec_from_file_location(name, STUDIES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def add_run_options(parser, out, packings: int = 6, workers: int = 2) -> None:
    """The options of a resumable study: --packings, --workers, --out (default ``out``), --report-only, --quiet."""
    parser.add_argument("--packings", type=int, default=packings)
    parser.add_argument("--workers", type=int, default=workers)
    parser.add_argument("--out", type=Path, default=out)
    parser.add_argument("--report-only", action="store_true", help="simulate nothing: report the stores")
    parser.add_argument("--quiet", action="store_true")


def check_run_options(parser, a, why: str = "a standard error needs two packings") -> None:
    """A one-line usage error (exit 2) for --packings < 2 or --workers < 1."""
    if a.packings < 2:
        parser.error(f"--packings {a.packings}: at least 2 ({why})")
    if a.workers < 1:
        parser.error(f"--workers {a.workers}: at least 1")
