"""``demcal reproduce [--out DIR]``: the paper's classical pipeline on the bundled data.

Writes ``DIR/report.md`` (every reproduced number beside the paper's, with differences and
the paper's inconsistencies), netCDF datasets, PNG plots and ``summary.json``; see
:mod:`inference.paper.reproduce`.
"""
from __future__ import annotations

from inference.cli._common import check_writable_dir


def register(subparsers):
    p = subparsers.add_parser("reproduce", help="reproduce Tao et al. (2023) Tables 3, 4, 6, Eq. 6 and the optimum",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="reproduce_out", metavar="DIR", help="output folder (default reproduce_out)")
    p.add_argument("--seed", type=int, default=0, help="seed of the optimiser's random starts (default 0)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-bayes", action="store_true",
                   help="skip the Bayesian calibration section (GP surrogate + emcee posterior vs the RSM optimum)")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from inference.paper.reproduce import PAPER, reproduce

    out = Path(args.out)
    check_writable_dir(args.out)  # before any work: a folder that is a file, or one we cannot write in
    bayes = None
    if not args.no_bayes:
        from inference.paper.bayes import paper_comparison

        def bayes(res, out_dir):
            return paper_comparison(out_dir, seed=res.seed, optimum=res.optimum.best,
                                    paper_optimum={n: float(v) for n, v in PAPER["optimum"].items()})

    res = reproduce(out, seed=args.seed, plots=not args.no_plots, bayesian_section=bayes)
    n = sum(len(d) for d in res.comparisons.values())
    bad = sum(int((d["match"] == "**NO**").sum()) for d in res.comparisons.values())
    n_files = sum(1 for f in out.iterdir() if f.is_file()) - 1
    print(f"wrote {out / 'report.md'} and {n_files} other files; "
          f"{n - bad} of {n} compared numbers match the paper, {bad} differ (listed in the report)")
    return 0
