"""``demcal design pb|bbd|ascent|lhs --factor NAME:LOW:HIGH ... [--center-points K] [--seed S] --out design.csv``.

Writes a design as a CSV that ``demcal simulate --design`` (or EDEM / LIGGGHTS) takes: a ``run`` column
and one column per factor in natural units (the factor names are the parameter names), preceded by
``#`` comment lines with the kind, generator, seed and factor levels.  Designs (pyDOE3):

* ``pb``: Plackett-Burman screening (``--runs`` a multiple of 4, default the smallest) plus
  ``--center-points`` centre runs, run order randomised with ``--seed``;
* ``bbd``: Box-Behnken (>= 3 factors) with ``--center-points`` (default 5); the factors from
  ``--factor`` or, with ``--from PATH_RUNS --response COL --target T``, around the best run of a
  simulated steepest-ascent path (its neighbours are the low/high levels; at an end of the path the end
  run and its neighbour, with a warning); factors held constant along the path stay constant;
* ``ascent``: a steepest-ascent path from a screening, ``--from screen.json`` (``demcal screen --out``)
  or ``--from RUNS --response COL --factor ...`` (the screening is fitted here): the path factors are
  ``--path-factor NAME`` (repeatable) or the ``--top K`` largest effects (default: the significant ones);
  ``--rule paper`` (Tao et al. 2023 Table 4: ``--steps`` equal steps from each factor's low to its high
  level, reversed for a negative effect) or ``--rule gradient`` (from the centre along the fitted
  gradient, ``--step`` coded units per step); with ``--target`` the direction heads towards it; the
  other screened factors are held at their centre;
* ``lhs``: Latin hypercube of ``--runs`` points (maximin).

``--json`` prints ``{"design", "runs", "factors" {NAME: {low, high}}, "seed", "out", "columns", ...}``
(``seed`` null for a steepest-ascent path, which has no randomness: its CSV header says "deterministic");
a design built ``--from`` a runs store (or a screening of one) also has ``at_rest`` and
``single_pile_means`` (see ``demcal screen``; ``--at-rest all|only`` as there).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from inference.cli import CLIError
from inference.cli._common import (add_at_rest_argument, check_writable_file, drop_missing, parse_factor_args,
                                   print_json, read_runs)

KINDS = ("pb", "bbd", "ascent", "lhs")
#: what the runs (or the screening) that a design was built from said about their piles (read_runs)
PILE_KEYS = ("at_rest", "single_pile_means")


def register(subparsers):
    p = subparsers.add_parser("design", help="write a design CSV: Plackett-Burman, Box-Behnken, steepest ascent, LHS",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("kind", choices=KINDS, help="pb, bbd, ascent or lhs")
    p.add_argument("--factor", action="append", default=[], metavar="NAME:LOW:HIGH",
                   help="factor and its natural values at coded -1/+1 (repeat per factor)")
    p.add_argument("--center-points", type=int, default=None, metavar="K",
                   help="centre runs (pb default 0, bbd default 5)")
    p.add_argument("--runs", type=int, default=None, metavar="N", help="pb: runs (multiple of 4); lhs: points")
    p.add_argument("--seed", type=int, default=0, help="seed of the run order / the hypercube (default 0)")
    p.add_argument("--from", dest="source", metavar="FILE",
                   help="ascent: screen.json or a runs file; bbd: the simulated ascent path (runs CSV or .nc)")
    p.add_argument("--response", metavar="COL", help="response column of the --from runs")
    p.add_argument("--target", type=float, metavar="VALUE", help="ascent: direction towards it; bbd: best run")
    p.add_argument("--rule", choices=("paper", "gradient"), default="paper", help="ascent path rule (default paper)")
    p.add_argument("--steps", type=int, default=6, metavar="N", help="ascent: steps (default 6)")
    p.add_argument("--step", type=float, default=0.5, metavar="S", help="ascent --rule gradient: coded step (0.5)")
    p.add_argument("--path-factor", action="append", default=[], metavar="NAME", help="ascent: factor on the path")
    p.add_argument("--top", type=int, default=None, metavar="K", help="ascent: the K largest |effects| on the path")
    p.add_argument("--replicates", choices=("stack", "mean"), default="mean",
                   help="for a .nc --from store: replicates as runs or their mean (default mean)")
    p.add_argument("--missing", choices=("error", "drop"), default="error",
                   help="--from runs without a response value: refuse (default) or leave them out with a warning")
    add_at_rest_argument(p)
    p.add_argument("--out", required=True, metavar="design.csv", help="the design CSV to write")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _count(name, v, minimum):
    if v is not None and v < minimum:
        raise CLIError(f"{name} {v} is out of range: allowed >= {minimum}")


def _classical(args):
    from surrogate import designs

    factors = parse_factor_args(args.factor)
    try:
        if args.kind == "pb":
            return designs.plackett_burman(factors, n_center=args.center_points or 0, n_runs=args.runs,
                                           seed=args.seed), {}
        if args.kind == "lhs":
            if args.runs is None:
                raise CLIError("lhs needs --runs N (the number of points)")
            return designs.latin_hypercube(factors, args.runs, seed=args.seed), {}
        cp = 5 if args.center_points is None else args.center_points
        return designs.box_behnken(factors, n_center=cp, seed=args.seed), {}
    except ValueError as exc:
        raise CLIError(str(exc)) from None


# ---- ascent ---------------------------------------------------------------------------------------

def _screening(args) -> dict:
    """``{factors: {name: {low, high}}, effects: {name: {effect, coef}}, coefficients: {Intercept}}``."""
    if args.source is None:
        raise CLIError("ascent needs --from screen.json (demcal screen --out) or --from RUNS --response COL")
    if args.source.endswith(".json"):
        try:
            d = json.loads(Path(args.source).read_text())
        except FileNotFoundError:
            raise CLIError(f"--from {args.source}: file not found") from None
        except (OSError, ValueError) as exc:
            raise CLIError(f"--from {args.source}: not a JSON file ({exc})") from None
        if not isinstance(d, dict) or not {"factors", "effects"} <= set(d):
            raise CLIError(f"--from {args.source}: not the JSON of demcal screen (needs 'factors' and 'effects')")
        return d
    from surrogate.screening import analyze_pb_table

    if not args.response:
        raise CLIError("ascent --from RUNS needs --response COL (and --factor for the screened factors)")
    df = read_runs(args.source, args.replicates, at_rest=args.at_rest, response=args.response, command="design")
    piles = {k: df.attrs.get(k) for k in PILE_KEYS}
    df = drop_missing(df, args.response, args.missing, "design")
    try:
        return {**analyze_pb_table(df, parse_factor_args(args.factor, df), args.response).to_dict(), **piles}
    except ValueError as exc:
        raise CLIError(str(exc)) from None


def _path_factors(args, scr) -> list:
    names = [n for n in scr["factors"] if not n.startswith("dummy")]
    if args.path_factor:
        bad = [n for n in args.path_factor if n not in names]
        if bad:
            raise CLIError(f"--path-factor {bad[0]!r} was not screened; screened: {names}")
        return list(args.path_factor)
    eff = {n: abs(scr["effects"][n]["effect"] or 0.0) for n in names}
    if args.top is not None:
        _count("--top", args.top, 1)
        return sorted(names, key=lambda n: -eff[n])[: args.top]
    sig = [n for n in scr.get("significant", []) if n in names]
    if not sig:
        raise CLIError("the screening found no significant factor (p < 0.05): choose the path with --top K "
                       "or --path-factor NAME")
    return sig


def _ascent(args):
    from surrogate import designs
    from surrogate.coding import Factor

    _count("--steps", args.steps, 2)
    scr = _screening(args)
    names = _path_factors(args, scr)
    factors = [Factor(n, scr["factors"][n]["low"], scr["factors"][n]["high"]) for n in names]
    coef = np.array([scr["effects"][n]["coef"] for n in names], dtype=float)
    up = True if args.target is None else args.target >= float(scr.get("mean") or 0.0)
    try:
        if args.rule == "paper":
            path = designs.steepest_ascent_path(factors, args.steps,
                                                directions=[1 if (c >= 0) == up else -1 for c in coef])
        else:
            path = designs.steepest_path_from_gradient(coef, factors, n_steps=args.steps, step=args.step,
                                                       direction="ascent" if up else "descent")
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    held = {n: 0.5 * (f["low"] + f["high"]) for n, f in scr["factors"].items()
            if n not in names and not n.startswith("dummy")}
    return path, held, {k: scr.get(k) for k in PILE_KEYS}


# ---- Box-Behnken around the best run of a path -------------------------------------------------------

def _path_runs(source, replicates, at_rest="all", response=None):
    """The runs of a simulated path and its parameter columns (a .nc store: its design parameters;
    a CSV: every column but run ids)."""
    df = read_runs(source, replicates, at_rest=at_rest, response=response, command="design")
    params = df.attrs.get("parameters") or [c for c in df.columns if c not in ("run", "replicate", "std_order")]
    return df, list(params)


def _bbd_from_path(args):
    from surrogate import designs
    from surrogate.ascent import ascent_table, bracket_levels

    if not args.response or args.target is None:
        raise CLIError("bbd --from PATH_RUNS needs --response COL and --target VALUE")
    df, params = _path_runs(args.source, args.replicates, args.at_rest, args.response)
    piles = {k: df.attrs.get(k) for k in PILE_KEYS}
    df = drop_missing(df, args.response, args.missing, "design")
    params = [c for c in params if c != args.response]
    varied = [c for c in params if df[c].nunique() > 1]
    names = [f.split(":")[0] for f in args.factor] or varied
    bad = [n for n in names if n not in varied]
    if bad:
        raise CLIError(f"--factor {bad[0]!r} does not vary along the path; it varies: {varied}")
    try:
        table = ascent_table(df, names, args.response, args.target)
        at_end = bool(table["best"].iloc[0] or table["best"].iloc[-1])
        factors = bracket_levels(table, names, at_end="clip")
        cp = 5 if args.center_points is None else args.center_points
        d = designs.box_behnken(factors, n_center=cp, seed=args.seed)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    if at_end:
        print("demcal design: warning: the best run is at an end of the path: the box is that run and its "
              "neighbour; extend the path to centre it", file=sys.stderr)
    held = {c: float(df[c].iloc[0]) for c in params if c not in names and df[c].nunique() == 1}
    return d, held, piles


def _seed(design):
    """The seed the design used, or None for a design without randomness (a steepest-ascent path: the
    designs record -1 there)."""
    seed = design.attrs.get("seed")
    if seed is None or int(seed) < 0:
        return None
    return int(seed)


def _write(design, held: dict, path: str, args) -> list:
    from surrogate.designs import design_table

    df = design_table(design).drop(columns="std_order")
    for n, v in held.items():
        df[n] = v
    levels = ", ".join(f"{f}:{lo:g}:{hi:g}" for f, lo, hi in
                       zip(design.factor.values, design.low.values, design.high.values))
    seed = _seed(design)
    generator = design.attrs.get('generator') or 'surrogate.designs'
    order = 'deterministic (no random run order)' if seed is None else f'seed {seed}'
    header = [f"# demcal design {args.kind}: {design.attrs.get('design')} ({generator}),"
              f" {order}, {design.sizes['run']} runs",
              f"# factors (natural values at coded -1/+1): {levels}"]
    if held:
        header.append("# held constant: " + ", ".join(f"{n}={v:g}" for n, v in held.items()))
    with open(path, "w") as fh:
        fh.write("\n".join(header) + "\n")
        df.to_csv(fh, float_format="%.10g")
    return ["run", *df.columns]


def run(args) -> int:
    check_writable_file(args.out)
    _count("--center-points", args.center_points, 0)
    piles = {}
    if args.kind == "ascent":
        design, held, piles = _ascent(args)
    elif args.kind == "bbd" and args.source is not None:
        design, held, piles = _bbd_from_path(args)
    else:
        if args.source is not None:
            raise CLIError(f"--from is for ascent and bbd, not {args.kind}")
        design, held = _classical(args)
    columns = _write(design, held, args.out, args)
    out = {"design": design.attrs.get("design"), "kind": args.kind, "runs": int(design.sizes["run"]),
           "factors": {str(f): {"low": float(lo), "high": float(hi)}
                       for f, lo, hi in zip(design.factor.values, design.low.values, design.high.values)},
           "held": held, "seed": _seed(design), "generator": design.attrs.get("generator"),
           "out": args.out, "columns": columns, **piles}
    if args.json:
        print_json(out)
    else:
        print(f"{out['design']}: {out['runs']} runs of {', '.join(out['factors'])} -> {args.out}")
    return 0
