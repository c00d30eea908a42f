"""``demcal screen RUNS --factor NAME:LOW:HIGH ... --response COL [--json]``: Plackett-Burman analysis.

RUNS is a CSV (one row per run) or the ``.nc`` store of ``demcal simulate`` (``--replicates stack``:
every replicate a run, the default; ``mean``: their mean).  LOW/HIGH are the natural values at coded
-1/+1 (``--factor NAME`` alone: the smallest and largest value in the runs).  Every run must be a
two-level point or a centre point.  ``--json`` prints one object with ``effects``, ``anova``,
``curvature``, ``factors``, ``significant`` and ``warnings`` (e.g. too few residual degrees of freedom;
see :meth:`surrogate.screening.ScreeningResult.to_dict`), and for a store ``at_rest`` (its piles that
never came to rest: kept with ``--at-rest all``, the default, left out with ``only``; named on stderr) and
``single_pile_means``; ``--out FILE.json`` writes the same object (the input of ``demcal design ascent
--from``).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from inference.cli import CLIError
from inference.cli._common import (drop_missing, add_factor_argument, add_runs_arguments, check_writable_file,
                                   parse_factor_args, print_json, read_runs)


def register(subparsers):
    p = subparsers.add_parser("screen", help="Plackett-Burman screening analysis of a CSV or .nc store of runs",
                              description=__doc__.split("\n\n")[0])
    add_runs_arguments(p)
    add_factor_argument(p)
    p.add_argument("--response", required=True, metavar="COL", help="response column")
    p.add_argument("--curvature", choices=["pooled", "separate"], default="pooled",
                   help="keep centre-point curvature in the residual (pooled, default) or as a model term")
    p.add_argument("--out", metavar="FILE.json", help="also write the --json object to this file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from surrogate.jsonable import jsonable
    from surrogate.screening import analyze_pb_table

    check_writable_file(args.out)
    df = read_runs(args.runs, args.replicates, at_rest=args.at_rest, response=args.response, command="screen")
    piles = {k: df.attrs.get(k) for k in ("at_rest", "single_pile_means")}
    df = drop_missing(df, args.response, args.missing, "screen")
    factors = parse_factor_args(args.factor, df)
    try:
        res = analyze_pb_table(df, factors, args.response, curvature=args.curvature)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    out = res.to_dict()
    out["runs_file"] = args.runs
    out.update(piles)
    if args.out:
        Path(args.out).write_text(json.dumps(jsonable(out), indent=1) + "\n")
    for w in res.warnings:
        print(f"demcal screen: warning: {w}", file=sys.stderr)
    if args.json:
        print_json(out)
    else:
        print(res.summary())
    return 0
