"""The native CPU pair kernel against the JAX one on the same pile state (a benchmark, not a test):
``compute_forces`` and a whole step of one copy, CPU ms per call, for ``force_kernel`` 'xla' and 'native',
and how far the two kernels' forces, torques and histories differ on that state (relative to the largest
magnitude of each). The state is built as ``profile_step.py`` builds it (``advance`` settle steps, then
``lift`` lift steps) with the JAX kernel.

    taskset -c 0 python benchmarks/native_kernel.py [--preset reduced] [--advance 3000] [--lift 2000]
        [--rolling-model edem] [--repeats 7] [--run-steps 400] [--json]
"""
import argparse
import dataclasses
import json
import os
import sys
import time

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
import numpy as np  # noqa: E402
import profile_step as ps  # noqa: E402
from jaxdem.physics import step as st  # noqa: E402
from jaxdem.physics.forces import compute_forces  # noqa: E402
from jaxdem.physics.integrate import sphere_positions  # noqa: E402
from jaxdem.scenarios.lifted_cylinder import get_preset  # noqa: E402
from jaxdem.scenarios.lifted_cylinder.build import build_scenario  # noqa: E402
from jaxdem.simulation import Simulation, broadcast_params  # noqa: E402


def _forces_once(cfg, state, bodies, params):
    """compute_forces of the whole batch at the state's sphere centres (no timing)."""
    xs = jax.vmap(sphere_positions)(state.pos, state.quat, bodies)
    blocks = st.contact_blocks(cfg, state.nbr)
    fn = jax.jit(lambda s, x: jax.vmap(lambda s1, x1, b1, p1: compute_forces(cfg, s1, x1, b1, p1, cfg.dt, blocks))(
        s, x, bodies, params))
    return [np.asarray(a) for a in fn(state, xs)]


def _rel_diff(a, b):
    scale = float(np.max(np.abs(a))) or 1.0
    return float(np.max(np.abs(a - b))) / scale


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="reduced")
    ap.add_argument("--advance", type=int, default=3000)
    ap.add_argument("--lift", type=int, default=2000)
    ap.add_argument("--rolling-model", default=None, help="default: the preset's")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--run-steps", type=int, default=400, help="real steps timed per kernel (x2)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    cfg = get_preset(a.preset)
    if a.rolling_model:
        cfg = dataclasses.replace(cfg, rolling_model=a.rolling_model)
    t0 = time.perf_counter()
    scn = build_scenario(cfg, {}, replicates=1, packing="per_run")
    sim, state, params = scn.sim, scn.state, scn.params
    sim_x = Simulation(dataclasses.replace(sim.config, force_kernel="xla"), sim.bodies_np)
    state, _ = ps._counts(sim_x, state, params, a.advance)
    if a.lift:
        params = params.with_wall_velocity(cylinder=0, velocity=(0.0, 0.0, cfg.lift_speed))
        state, _ = ps._counts(sim_x, state, params, a.lift)
    pb = broadcast_params(params, 1, sim.dtype)
    bodies = sim.bodies(1)
    n_c = int(np.asarray(state.nbr.n_c).max())
    print(f"{a.preset}: state after {a.advance} + {a.lift} steps ({time.perf_counter() - t0:.0f} s); near pairs {n_c}",
          flush=True)
    out = {"preset": a.preset, "advance": a.advance, "lift": a.lift, "near_pairs": n_c,
           "rolling_model": sim.config.rolling_model, "kernels": {}}
    results = {}
    for kernel in ("xla", "native", "xla", "native"):
        sim_k = Simulation(dataclasses.replace(sim.config, force_kernel=kernel), sim.bodies_np)
        parts = ps._parts(sim_k, bodies, pb)
        f_cpu, _ = ps._timed(parts["forces"], state, a.repeats)
        s_cpu, _ = ps._timed(parts["step"], state, a.repeats)
        results[kernel] = _forces_once(sim_k.config, state, bodies, pb)
        rec = out["kernels"].setdefault(kernel, {"forces_ms": [], "step_ms": []})
        rec["forces_ms"].append(1e3 * f_cpu)
        rec["step_ms"].append(1e3 * s_cpu)
        print(f"{kernel:7s} compute_forces {1e3 * f_cpu:7.3f} ms CPU ({1e6 * f_cpu / max(n_c, 1):.3f} us per near "
              f"pair)   step {1e3 * s_cpu:7.3f} ms CPU", flush=True)
    for kernel in ("xla", "native", "xla", "native"):  # real steps (with their list updates) from the same state
        sim_k = Simulation(dataclasses.replace(sim.config, force_kernel=kernel), sim.bodies_np)
        ps._counts(sim_k, state, params, a.run_steps, chunk=a.run_steps)  # compile
        c0 = time.process_time()
        _, builds = ps._counts(sim_k, state, params, a.run_steps, chunk=a.run_steps)
        ms = 1e3 * (time.process_time() - c0) / a.run_steps
        out["kernels"][kernel].setdefault("run_ms_per_step", []).append(ms)
        print(f"{kernel:7s} {a.run_steps} real steps: {ms:7.3f} ms CPU per step ({builds:.0f} builds per 1000)",
              flush=True)
    names = ("force", "torque", "hist_t", "hist_r", "wall_hist_t", "wall_hist_r")
    out["relative_difference"] = {n: _rel_diff(x, y) for n, x, y in zip(names, results["xla"], results["native"])}
    for k in out["kernels"].values():
        k["forces_ms_median"] = float(np.median(k["forces_ms"]))
        k["step_ms_median"] = float(np.median(k["step_ms"]))
        k["run_ms_per_step_median"] = float(np.median(k["run_ms_per_step"]))
    out["forces_ratio"] = out["kernels"]["xla"]["forces_ms_median"] / out["kernels"]["native"]["forces_ms_median"]
    out["step_ratio"] = out["kernels"]["xla"]["step_ms_median"] / out["kernels"]["native"]["step_ms_median"]
    out["run_ratio"] = (out["kernels"]["xla"]["run_ms_per_step_median"]
                        / out["kernels"]["native"]["run_ms_per_step_median"])
    print("largest difference xla vs native, relative to the largest magnitude:",
          {k: f"{v:.2e}" for k, v in out["relative_difference"].items()})
    print(f"forces {out['forces_ratio']:.2f}x, step {out['step_ratio']:.2f}x, real steps {out['run_ratio']:.2f}x "
          "(xla / native CPU ms)")
    if a.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
