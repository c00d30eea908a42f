"""Active (sequential) calibration: how many simulator runs until the posterior has settled?

    python studies/active_calibration.py [--simulator synthetic|jaxdem] [--preset tiny] [--seed 0]
                                         [--observed 25.34] [--batch 3] [--max-runs 40] [--out studies/out]

Each new batch of runs goes where the GP is most uncertain near the observed angle
(:func:`inference.calibration.active.sequential_calibration`); the loop stops when the posterior
predictive is within 0.5 deg of the observation, the simulation at the previous MAP is too, and the
94 % HDI widths stopped shrinking (< 10 % change).  The count is compared with the classical pipeline
of Tao et al. (2023): PB 15 runs x 5 replicates + 6 steepest ascent + 17 BBD + 5 verification = 103.

Simulators:

* ``synthetic`` (default): a stand-in for the DEM whose truth is known: the quadratic response surface
  fitted to the paper's Table 5 plus Gaussian scatter with the pure-error sd of its centre points.
  This measures the *algorithm's* run count on a response like the paper's, in seconds.
* ``jaxdem``: :func:`jaxdem.scenarios.lifted_cylinder.simulate_repose` (lifted-cylinder test), one batched call
  per batch.
  On CPU only the ``tiny`` preset (24 seeds) is affordable; its piles are far smaller than the paper's,
  so its angles are not the paper's and 25.34 deg may be out of reach (a smoke run of the loop, not a
  calibration of green onion seeds).  Use ``--preset reduced``/``paper`` on a GPU.
"""
from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from inference.calibration import compare_with_optimum, plots  # noqa: E402
from inference.paper.bayes import ASSUMED_PHOTO_SD_DEG  # noqa: E402
from inference.calibration.active import sequential_calibration  # noqa: E402

CLASSICAL_RUNS = {"Plackett-Burman (15 x 5 replicates)": 75, "steepest ascent": 6, "Box-Behnken": 17,
                  "verification (5 replicates)": 5}  # Tao et al. 2023, reference count


def synthetic_simulator(seed: int = 0):
    """Truth = quadratic RSM of Table 5 (fitted here) + N(0, pure-error sd) scatter per run."""
    from surrogate.paper_data import bbd_factors, load_table5_bbd
    from surrogate.rsm import fit_quadratic_table

    bbd = load_table5_bbd()
    rsm = fit_quadratic_table(bbd, bbd_factors(bbd), "repose_angle")
    sd = float(np.sqrt(rsm.pure_error["ms"]))

    def simulate(x, call_seed):
        rng = np.random.default_rng(np.random.SeedSequence([seed, int(call_seed)]))
        return rsm.predict(np.asarray(x, float)) + sd * rng.standard_normal(len(x))

    return simulate, rsm, sd


def jaxdem_simulator(preset: str, replicates: int = 1):
    from jaxdem.scenarios.lifted_cylinder import simulate_repose

    names = ("friction_pw", "friction_pp", "rolling_friction_pp")

    def simulate(x, call_seed):
        x = np.asarray(x, float)
        ds = simulate_repose({n: x[:, j] for j, n in enumerate(names)}, preset=preset, replicates=replicates,
                             seed=int(call_seed), progress=False, measure_image=False)
        return ds["repose_angle"].mean("replicate").values

    return simulate


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--simulator", choices=("synthetic", "jaxdem"), default="synthetic")
    ap.add_argument("--preset", default="tiny", help="jaxdem preset (default tiny)")
    ap.add_argument("--observed", type=float, default=None, help="observed angle (default: the paper's 25.34)")
    ap.add_argument("--photo-sd", type=float, default=ASSUMED_PHOTO_SD_DEG, help="ASSUMED sd of one photo (deg)")
    ap.add_argument("--batch", type=int, default=3)
    ap.add_argument("--initial", type=int, default=6)
    ap.add_argument("--max-runs", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=1,
                    help="also rerun the loop with seeds seed+1 .. seed+repeats-1 and tabulate the run counts")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "out"))
    args = ap.parse_args(argv)
    warnings.filterwarnings("ignore", category=FutureWarning)
    from inference.observations import paper_observations
    from surrogate.optimize import optimize_target
    from surrogate.paper_data import bbd_factors

    t0 = time.time()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    obs = paper_observations()
    observed = float(obs["repose_angle_mean"]) if args.observed is None else args.observed
    n_photos = int(obs["repose_angle_n"])
    f = bbd_factors()
    names = [a.name for a in f]
    lower, upper = [a.low for a in f], [a.high for a in f]
    truth = None
    if args.simulator == "synthetic":
        simulate, truth, sim_sd = synthetic_simulator(args.seed)
        sim_note = (f"synthetic DEM: quadratic RSM of Table 5 + N(0, {sim_sd:.3f}^2) scatter (pure-error sd)")
    else:
        simulate = jaxdem_simulator(args.preset)
        sim_note = f"jaxdem lifted-cylinder test, preset {args.preset!r}, 1 replicate per run"
    res = sequential_calibration(simulate, names, lower, upper, observed, observation_sd=args.photo_sd,
                                 n_observations=n_photos, n_initial=args.initial, batch_size=args.batch,
                                 max_runs=args.max_runs, seed=args.seed)
    tag = f"active_{args.simulator}" + ("" if args.simulator == "synthetic" else f"_{args.preset}")
    res.history.attrs["simulator"] = sim_note
    res.history.to_netcdf(out / f"{tag}_history.nc")
    res.runs_dataset().to_netcdf(out / f"{tag}_runs.nc")
    res.calibration.to_netcdf(out / f"{tag}_posterior.nc")
    h = res.history
    classical = sum(CLASSICAL_RUNS.values())
    lines = [f"# Active calibration ({args.simulator})", "", f"Simulator: {sim_note}.",
             f"Observed {observed:g} deg (n = {n_photos}, ASSUMED photo sd {args.photo_sd:g} deg); box: "
             + ", ".join(f"{n} [{a:g}, {b:g}]" for n, a, b in zip(names, lower, upper))
             + f"; {args.initial} Latin-hypercube start runs, batches of {args.batch} (MAP + {args.batch - 1} "
             f"acquisition points), seed {args.seed}.", "",
             "| iteration | runs | posterior predictive (deg) | sim. at previous MAP (deg) | "
             + " | ".join(f"{n} HDI width" for n in names) + " | max rel. change | sampler |",
             "|---|---|---|---|" + "---|" * (len(names) + 2)]
    for i in range(h.sizes["iteration"]):
        lines.append(f"| {i} | {int(h.n_runs[i])} | {float(h.predictive_mean[i]):.2f} +- "
                     f"{float(h.predictive_sd[i]):.2f} | {float(h.sim_at_previous_map[i]):.2f} | "
                     + " | ".join(f"{v:.4f}" for v in h.hdi_width.values[i])
                     + f" | {float(h.max_rel_width_change[i]):.2f} | "
                     f"{'ok' if int(h.sampler_converged[i]) else 'NOT converged'} |")
    lines += ["", ("Stopping rule met after **%d simulator runs**" % res.n_runs_needed) if res.stopped
              else f"Stopping rule NOT met within {args.max_runs} runs.",
              f"Classical pipeline (Tao et al. 2023): {classical} DEM runs ("
              + ", ".join(f"{k} {v}" for k, v in CLASSICAL_RUNS.items())
              + "), ending with one point and no uncertainty. "
              "Like for like: this loop starts from the BBD box, which the classical pipeline found only after "
              "screening and steepest ascent (81 runs); within that box the classical count is 17 BBD + 5 "
              "verification = 22 runs, and the screening question (which parameters matter) is not asked here.", ""]
    final = res.calibration
    if truth is not None:
        sol = optimize_target(truth, observed, seed=args.seed)
        cmp_ = compare_with_optimum(final, sol.best)
        lp = final.run.log_prob.reshape(-1)
        thr = np.quantile(lp, 0.06)
        xs = np.column_stack([sol.iso_points[n].to_numpy() for n in names])
        share = float(np.mean(final.log_posterior(xs) >= thr))
        lines += ["Final posterior beside the truth's target optimum (known here):", "", cmp_.markdown(), "",
                  "Share of the truth's iso-surface (sampled points) inside the final 94% HPD region: "
                  f"{share:.2f}.", ""]
        plots.pair_plot(final, out / f"{tag}_pair.png", sol.best, solution_set=sol.iso_points,
                        title=f"Active calibration posterior after {len(res.y)} runs (synthetic truth)")
    else:
        plots.pair_plot(final, out / f"{tag}_pair.png", None,
                        title=f"Active calibration posterior after {len(res.y)} runs ({args.simulator})")
    if args.repeats > 1:
        counts = [(args.seed, res.n_runs_needed, res.stopped)]
        for sd in range(args.seed + 1, args.seed + args.repeats):
            sim_r = synthetic_simulator(sd)[0] if args.simulator == "synthetic" else simulate
            r = sequential_calibration(sim_r, names, lower, upper, observed, observation_sd=args.photo_sd,
                                       n_observations=n_photos, n_initial=args.initial, batch_size=args.batch,
                                       max_runs=args.max_runs, seed=sd, log=lambda *a: None)
            counts.append((sd, r.n_runs_needed, r.stopped))
        n = np.array([c[1] for c in counts])
        lines += [f"Run counts over {len(counts)} seeds: " + ", ".join(
                      f"seed {c[0]}: {c[1]}{'' if c[2] else ' (not stopped)'}" for c in counts)
                  + f"; median {np.median(n):g}, range {n.min()}-{n.max()}.", ""]
    rerun = " ".join(sys.argv[1:]) if argv is None else " ".join(argv)
    lines.append(f"Run time {time.time() - t0:.0f} s. Rerun: `python studies/active_calibration.py {rerun}`.")
    (out / f"{tag}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
