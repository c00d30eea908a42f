"""``demcal rsm RUNS --factor NAME:LOW:HIGH ... --response COL [--target VALUE] [--json]``.

Fits the full quadratic response surface (coded -1/+1 = LOW/HIGH natural values; ``--factor NAME``
alone takes them from the runs) to a CSV or the ``.nc`` store of ``demcal simulate``
(``--replicates stack|mean``) with Design-Expert ANOVA, fit statistics and canonical analysis; with
``--target`` also the desirability optimum for "response = target" inside the design box and the range
of each factor on the iso-surface of solutions.  ``--json`` prints one object with keys
``coefficients``, ``coefficients_natural``, ``anova``, ``r2``, ``adj_r2``, ``pred_r2``,
``cv_percent``, ``adeq_precision``, ``lack_of_fit``, ``pure_error``, ``stationary_point``
and, with ``--target``, ``optimum`` and ``solution_ranges``; for a ``.nc`` store also ``at_rest`` and
``single_pile_means`` (piles that never came to rest, ``--at-rest all|only``; see ``demcal screen``).
"""
from __future__ import annotations

from inference.cli import CLIError
from inference.cli._common import (add_factor_argument, add_runs_arguments, drop_missing, parse_factor_args, print_json,
                                   read_runs, with_units)


def register(subparsers):
    p = subparsers.add_parser("rsm", help="quadratic response surface (ANOVA, canonical analysis, target optimum)",
                              description=__doc__.split("\n\n")[0])
    add_runs_arguments(p)
    add_factor_argument(p)
    p.add_argument("--response", required=True, metavar="COL", help="response column")
    p.add_argument("--target", type=float, default=None, metavar="VALUE",
                   help="find settings with predicted response = VALUE inside the design box")
    p.add_argument("--seed", type=int, default=0, help="seed of the optimiser's random starts (default 0)")
    p.add_argument("--starts", type=int, default=50, help="number of optimiser starts (default 50)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from surrogate.optimize import optimize_target
    from surrogate.rsm import fit_quadratic_table

    if args.starts < 1:
        raise CLIError(f"--starts must be >= 1, got {args.starts}")
    df = read_runs(args.runs, args.replicates, at_rest=args.at_rest, response=args.response, command="rsm")
    piles = {k: df.attrs.get(k) for k in ("at_rest", "single_pile_means")}
    df = drop_missing(df, args.response, args.missing, "rsm")
    factors = with_units(parse_factor_args(args.factor, df), df)
    try:
        model = fit_quadratic_table(df, factors, args.response,
                                    response_units=(df.attrs.get("units") or {}).get(args.response, ""))
        sol = (optimize_target(model, args.target, n_starts=args.starts, seed=args.seed)
               if args.target is not None else None)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    if args.json:
        out = model.to_dict()
        if sol is not None:
            out.update(sol.to_dict())
        out.update(piles)
        print_json(out)
    else:
        print(model.summary())
        if sol is not None:
            print()
            print(sol.summary())
    return 0
