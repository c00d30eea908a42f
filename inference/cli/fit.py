"""``demcal fit --lab PATH --factor NAME:LOW:HIGH ... [--budget N] [--out DIR]``: calibrate with the DEM in the loop.

The lab (``--lab``): a CSV of per-pile measurements (one row per lab pile, columns named like the runs store's
variables), a runs store of lab piles (jaxdem or LIGGGHTS), an observation Dataset (``demcal observe``) or a
folder of pile files (``demcal measure-pile`` formats, measured with the preset's own measurement).  Every
observable the lab has and the engine produces is calibrated jointly (or those of ``--response``), with the
correlation of the observables of one pile estimated from the lab's and the simulated piles.  The noise of the
lab's mean comes from its replicates; a lab of one pile needs ``--lab-sd NAME=SD`` for each observable.
The loop: a Latin-hypercube start, then batches of ``--batch`` piles (the MAP and the points where a pile
informs the posterior most), until the posterior is stable or ``--budget`` piles (or ``--cpu-hours``) are
spent.  Every pile goes into ``OUT/runs.nc``; kill it and rerun the same command: it resumes, every pile
simulated once.  ``--discrepancy NAME=SD`` adds a model-discrepancy term to an observable (stated in every
output).  ``OUT`` gets ``posterior.nc`` (arviz), ``summary.json``, ``report.md`` and its figures; ``--json``
prints the summary.  docs/inference.md, "Calibrating your seed".
"""
from __future__ import annotations

import math
import sys

from inference.cli import CLIError
from inference.cli._common import (check_writable_dir, parse_assignments, parse_config_assignments,
                                  parse_factor_args, print_json)

PRESET_CHOICES = ("tiny", "reduced", "calibration", "medium", "paper", "paper_100mm")


def register(subparsers):
    p = subparsers.add_parser("fit", help="calibrate parameters with the DEM in the loop (resumable, on Dask)",
                              description=__doc__.split("\n\n")[0])
    a = p.add_argument
    a("--lab", required=True, metavar="PATH", help="lab piles: CSV, runs store (.nc), observation Dataset (.nc) "
                                                   "or a folder of pile files")
    a("--factor", action="append", default=[], metavar="NAME:LOW:HIGH", help="a calibrated parameter and its "
                                                                               "range, SI units (repeatable)")
    a("--budget", type=int, default=60, metavar="N", help="most piles simulated (default 60)")
    a("--cpu-hours", type=float, default=None, metavar="H", help="also stop after H CPU-hours of DEM")
    a("--prior", action="append", default=[], metavar="NAME=normal:MU:SD",
      help="informative normal prior truncated to the range (repeatable; others uniform)")
    a("--set", dest="sets", action="append", default=[], metavar="NAME=VALUE",
      help="a fixed parameter's value, SI units (repeatable; the rest at their defaults)")
    a("--preset", default=None, metavar="NAME", help="DEM configuration (default: the lab store's, else medium)")
    a("--config", dest="configs", action="append", default=[], metavar="FIELD=VALUE",
      help="change a preset field, e.g. rolling_model=cdt (repeatable)")
    a("--engine", default="jaxdem", choices=["jaxdem", "liggghts"], help="the DEM in the loop (default jaxdem)")
    a("--scenario", default="lifted_cylinder", metavar="NAME", help="the virtual test (default lifted_cylinder)")
    a("--response", action="append", default=[], metavar="NAME",
      help="an observable calibrated (repeatable; default every observable the lab has and the engine produces)")
    a("--lab-sd", action="append", default=[], metavar="NAME=SD", help="the s.d. of one lab pile of an observable "
                                                                       "(needed where the lab gives none)")
    a("--photo-angle", default="repose_angle_silhouette", metavar="NAME",
      help="the simulated angle an observation Dataset's photo repose_angle is (default repose_angle_silhouette)")
    a("--discrepancy", action="append", default=[], metavar="NAME=SD",
      help="model-discrepancy s.d. of an observable, its units (repeatable; default none)")
    a("--batch", type=int, default=None, metavar="N", help="piles per batch (default: 2, or the workers if more)")
    a("--initial", type=int, default=None, metavar="N", help="piles of the start design (default 3 per factor)")
    a("--workers", type=int, default=None, metavar="N", help="an embedded Dask cluster of N worker processes")
    a("--scheduler", default=None, metavar="ADDRESS", help="an existing Dask cluster, e.g. tcp://host:8786")
    a("--seed", type=int, default=0, help="seed of the design, the packings and the sampler (default 0)")
    a("--out", default="fit_out", metavar="DIR", help="output folder (default fit_out); a rerun resumes it")
    a("--reference", action="append", default=[], metavar="LABEL:NAME=V,...",
      help="a parameter set marked on the corner plot, e.g. paper:friction_pw=0.31,friction_pp=0.424")
    a("--liggghts", default=None, metavar="PATH", help="the LIGGGHTS executable for --engine liggghts")
    a("--keep-positions", action="store_true", help="store the final sphere positions of every pile")
    a("--sampler", default="full", choices=["full", "quick"],
      help="emcee: full (the final posterior run for 50 autocorrelation times) or quick (short chains, for checks)")
    a("--kernel", default=None,
      help="the GPs' kernel: quad+matern52, quad+matern32, matern52, matern32 or rbf (surrogate.gp.KERNELS; "
           "default: inference.fit.FitSettings')")
    a("--gp-hyperparameters", "--length-scales", dest="length_scales", default="integrated",
      choices=["integrated", "sampled", "fitted"],
      help="the GPs' hyper-parameters: integrated: the length scales integrated over (default); sampled: that in "
           "the loop, and every hyper-parameter sampled for the final posterior (issue #38); fitted: taken as known "
           "(the fits made before 2026-12-25 resume only with fitted)")
    a("--surrogate-errors", default="correlated", choices=["correlated", "independent"],
      help="the GPs' errors across observables: correlated as the piles (default, issue #38) or independent (the "
           "fit before 2026-12-25)")
    a("--likelihood", default="gaussian", choices=["gaussian", "implausibility"],
      help="the likelihood's form: gaussian (the density, default) or implausibility (history matching's: the GPs' "
           "variance widens the posterior but does not penalise where they are unsure; issue #38)")
    a("--json", action="store_true", help="print the summary as one JSON object")
    a("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    """Check everything (nothing written on a bad input), then run or resume the calibration."""
    from jaxdem.campaigns.compile_cache import enable_compilation_cache

    job = _checked(args)
    enable_compilation_cache()
    result = _run(args, job)
    from inference.fit import write_outputs

    s = write_outputs(result, job["lab"], args.out, engine=args.engine, preset=job["preset"], config=job["configs"],
                      references=job["references"], fixed=_fixed(job))
    if args.json:
        print_json(s)
    else:
        _print(s, args.out)
    return 0


def _checked(args) -> dict:
    from inference.fit import FitSettings, FitMismatch
    from inference.fit.loop import check_state

    if args.budget < 1:
        raise CLIError(f"--budget {args.budget} is out of range: allowed >= 1")
    scenario = _scenario(args.scenario)
    factors = _factors(args, scenario)
    sets = _sets(args, scenario, factors)
    configs = parse_config_assignments(args.configs) if args.scenario == "lifted_cylinder" else {}
    lab = _lab(args)
    preset = _preset(args, lab, scenario)
    lab = _observables(args, lab)
    engine_options = _engine(args, scenario, preset, configs)
    priors = _priors(args, factors)
    workers = _workers(args)
    batch = args.batch if args.batch is not None else max(2, workers)
    try:
        settings = FitSettings(factors, lab.observables, int(args.budget), batch=int(batch), n_initial=args.initial,
                               priors=priors, discrepancy=_discrepancy(args, lab), seed=int(args.seed),
                               cpu_hours=_cpu_hours(args), length_scales=args.length_scales,
                               surrogate_errors=args.surrogate_errors, likelihood=args.likelihood,
                               **({} if args.kernel is None else {"kernel": args.kernel}), **_samplers(args))
    except ValueError as exc:
        raise CLIError(_option_words(str(exc))) from None
    check_writable_dir(args.out)
    from pathlib import Path

    try:
        check_state(Path(args.out), settings.identity())
    except FitMismatch as exc:
        raise CLIError(str(exc)) from None
    return dict(scenario=scenario, factors=factors, sets=sets, configs=configs, lab=lab, preset=preset,
                engine_options=engine_options, settings=settings, workers=workers,
                references=_references(args, factors))


def _samplers(args) -> dict:
    from inference.fit.loop import QUICK_SAMPLER

    return {} if args.sampler == "full" else {"loop_sampler": dict(QUICK_SAMPLER), "final_sampler": dict(QUICK_SAMPLER)}


def _option_words(msg: str) -> str:
    for field, option in (("kernel ", "--kernel "), ("length_scales ", "--gp-hyperparameters ")):
        if msg.startswith(field):
            return option + msg[len(field):]
    return (msg.replace("budget ", "--budget ", 1).replace("batch ", "--batch ", 1)
            .replace("initial design ", "--initial ", 1))


def _scenario(name: str):
    from jaxdem.scenarios import REGISTRY

    if name not in REGISTRY:
        raise CLIError(f"--scenario {name!r} is not known; known: {', '.join(sorted(REGISTRY))}")
    return REGISTRY[name]


def _factors(args, scenario) -> list:
    if not args.factor:
        raise CLIError("at least one --factor NAME:LOW:HIGH is required (what is calibrated)")
    if any(":" not in s for s in args.factor):
        bad = next(s for s in args.factor if ":" not in s)
        raise CLIError(f"--factor {bad!r} is not NAME:LOW:HIGH")
    factors = parse_factor_args(args.factor)
    for f in factors:
        if f.name not in scenario.parameters:
            raise CLIError(f"--factor {f.name!r} is not a parameter of the {scenario.name} scenario; allowed: "
                           f"{', '.join(scenario.parameters)}")
        par = scenario.parameters[f.name]
        import numpy as np

        if not par.inside(np.array([f.low, f.high])).all():
            raise CLIError(f"--factor {f.name}:{f.low:g}:{f.high:g} is outside the parameter's allowed range "
                           f"{par.allowed}")
    return factors


def _sets(args, scenario, factors) -> dict:
    sets = parse_assignments(args.sets, "--set")
    for k in sets:
        if k not in scenario.parameters:
            raise CLIError(f"--set {k!r} is not a parameter; allowed: {', '.join(scenario.parameters)}")
        if k in {f.name for f in factors}:
            raise CLIError(f"--set {k!r} is also a --factor: a parameter is either calibrated or fixed")
    scenario.validate(sets)
    return sets


def _lab(args):
    from inference.fit import read_lab

    return read_lab(args.lab, preset=args.preset or "medium", photo_angle=args.photo_angle)


def _preset(args, lab, scenario) -> str:
    preset = args.preset or (lab.preset if lab.kind == "store" else None) or (
        "medium" if scenario.name == "lifted_cylinder" else scenario.default_preset)
    if scenario.name == "lifted_cylinder" and preset not in PRESET_CHOICES:
        raise CLIError(f"--preset {preset!r} is not known; allowed: {', '.join(PRESET_CHOICES)}")
    if lab.kind == "store" and lab.preset not in (None, "None") and lab.preset != preset:
        raise CLIError(f"--lab {args.lab} holds piles of the {lab.preset!r} preset, the calibration runs {preset!r}: "
                       f"give --preset {lab.preset} (or a lab of the same preset)")
    return str(preset)


def _engine(args, scenario, preset, configs) -> dict:
    if args.engine != "liggghts":
        if args.liggghts is not None:
            raise CLIError("--liggghts needs --engine liggghts")
        return {}
    from jaxdem.campaigns.engines import get_engine
    from jaxdem.scenarios.lifted_cylinder.liggghts import find_liggghts

    get_engine("liggghts").check(scenario, scenario.make_config(preset, **configs))
    return {"liggghts": find_liggghts(args.liggghts)}


def _observables(args, lab):
    from inference.fit import check_observables, default_observables

    names = list(dict.fromkeys(r.strip() for item in args.response for r in item.split(",") if r.strip()))
    if names:
        if len(names) != sum(len([r for r in item.split(",") if r.strip()]) for item in args.response):
            raise CLIError("--response: an observable is given twice")
        names = check_observables(names, lab.observables, args.engine)
    else:
        names = default_observables(lab.observables, args.engine)
        if not names:
            raise CLIError(f"--lab {args.lab}: none of its observables ({', '.join(lab.observables)}) is produced by "
                           f"the {args.engine} engine")
    stated = parse_assignments(args.lab_sd, "--lab-sd")
    for k, v in stated.items():
        if k not in names:
            raise CLIError(f"--lab-sd {k!r} is not a calibrated observable ({', '.join(names)})")
        if not (math.isfinite(v) and v > 0):
            raise CLIError(f"--lab-sd {k}={v:g} is out of range: allowed > 0")
    return lab.select(list(names), stated)


def _priors(args, factors) -> dict:
    from inference.calibration import parse_prior_spec

    priors = dict(parse_prior_spec(s) for s in args.prior)
    names = [f.name for f in factors]
    for k in priors:
        if k not in names:
            raise CLIError(f"--prior {k!r} is not a --factor ({', '.join(names)})")
    return priors


def _discrepancy(args, lab) -> dict:
    d = parse_assignments(args.discrepancy, "--discrepancy")
    for k, v in d.items():
        if k not in lab.observables:
            raise CLIError(f"--discrepancy {k!r} is not a calibrated observable ({', '.join(lab.observables)})")
        if not (math.isfinite(v) and v >= 0):
            raise CLIError(f"--discrepancy {k}={v:g} is out of range: allowed >= 0")
    return d


def _workers(args) -> int:
    if args.workers is not None and args.scheduler is not None:
        raise CLIError("--workers and --scheduler exclude each other")
    if args.workers is not None and args.workers < 1:
        raise CLIError(f"--workers {args.workers} is out of range: allowed >= 1")
    if args.scheduler is not None:
        from jaxdem.campaigns.dask import is_address

        if not is_address(args.scheduler):
            raise CLIError(f"--scheduler {args.scheduler!r} is not a scheduler address (tcp://HOST:PORT)")
    return int(args.workers or 1)


def _cpu_hours(args):
    if args.cpu_hours is not None and not (math.isfinite(args.cpu_hours) and args.cpu_hours > 0):
        raise CLIError(f"--cpu-hours {args.cpu_hours:g} is out of range: allowed > 0")
    return args.cpu_hours


def _references(args, factors) -> dict:
    out = {}
    for item in args.reference:
        label, _, rest = item.partition(":")
        if not rest:
            raise CLIError(f"--reference {item!r} is not LABEL:NAME=VALUE,...")
        out[label] = parse_assignments(rest.split(","), "--reference")
    return out


def _run(args, job):
    from jaxdem.campaigns.dask import resolve_client
    from inference.fit import CampaignSimulator, run_fit

    settings = job["settings"]
    client = "local" if args.workers and args.workers > 1 else args.scheduler
    image = any(q in settings.observables for q in ("repose_angle_image", "repose_angle_silhouette"))
    options = {"measure_image": image, "store_positions": bool(args.keep_positions)} \
        if args.scenario == "lifted_cylinder" else {}
    from pathlib import Path

    with resolve_client(client, job["workers"] if client == "local" else None) as c:
        sim = CampaignSimulator(Path(args.out) / "runs.nc", job["factors"], job["sets"], args.scenario, job["preset"],
                                args.engine, job["configs"], options, int(args.seed), c, job["workers"],
                                job["engine_options"])
        return run_fit(sim, job["lab"], settings, args.out, progress=not args.quiet,
                       log=None if args.quiet or args.json else (lambda m: print(m, file=sys.stderr)))


def _fixed(job) -> dict:
    """Every parameter that is not calibrated, at its --set value or its default (SI)."""
    names = {f.name for f in job["factors"]}
    return {k: float(job["sets"].get(k, p.default)) for k, p in job["scenario"].parameters.items() if k not in names}


def _print(s: dict, out) -> None:
    print(f"demcal fit: {s['piles']} piles, {s['cpu_hours']:.3g} CPU-hours, stopped by {s['stopped_by']}, "
          f"{'converged' if s['converged'] else 'NOT converged'}")
    for n, p in s["parameters"].items():
        print(f"  {n:24s} median {p['median']:.4g}  94 % HDI [{p['hdi_94'][0]:.4g}, {p['hdi_94'][1]:.4g}]  "
              f"(range {p['prior_range'][0]:g}-{p['prior_range'][1]:g})")
    print(f"written: {out}/summary.json, posterior.nc, report.md")
