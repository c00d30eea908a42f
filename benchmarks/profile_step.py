"""Where a step of the lifted-cylinder test goes (a benchmark, not a test): CPU and wall ms per part.

The scenario is a preset (default ``medium``: 2000 seeds) at the paper optimum, one batch of ``--batch``
copies built exactly as :func:`jaxdem.scenarios.lifted_cylinder.simulate_repose` builds it; it is advanced
``--advance`` steps of the settle phase (so the fill is a dense, slowly moving bed), optionally lifted for
``--lift`` steps (a flowing pile), and then each part of one step is timed as its own jitted, vmapped
function (median of ``--repeats`` calls of 10 iterations each):

  kick_drift         both the first half kick and the drift (rigid rotation), per copy
  sphere_positions   sphere centres from body poses
  forces             compute_forces over the near-contact list (pairs + walls + gravity)
  rebuild            one Verlet build (cell binning, 14-cell half stencil, sort, history remap, near list)
  refresh            one near-contact refresh (compaction of the Verlet list)
  step               a whole step inside a fori_loop (what ``Simulation.run`` executes)

It also counts, over the advanced steps, the Verlet builds and the near refreshes per 1000 steps, and
prints the list sizes (Verlet pairs, near pairs, capacities), so the amortised cost per step is
``rebuild x builds/step + refresh x refreshes/step + forces + kick_drift + sphere_positions``.

    python benchmarks/profile_step.py [--preset medium] [--batch 1] [--advance 3000] [--lift 2000] [--json]
"""
from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np


def _timed(fn, state, repeats):
    """Median CPU and wall seconds of one call of ``fn(state, k)`` (jitted; 10 calls per sample, k the
    call's index: the parts perturb their sphere centres by k x 1e-30 m, which changes no value but keeps
    XLA from hoisting a build of unchanged positions out of the loop)."""
    g = jax.jit(lambda s: jax.lax.fori_loop(0, 10, lambda k, c: fn(c, k), s))
    jax.block_until_ready(g(state))
    cpu, wall = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        jax.block_until_ready(g(state))
        wall.append((time.perf_counter() - t0) / 10)
        cpu.append((time.process_time() - c0) / 10)
    return float(np.median(cpu)), float(np.median(wall))


def _parts(sim, bodies, params):
    """The parts of one step as state -> state functions (each vmapped over the batch)."""
    from jaxdem.physics import step as st
    from jaxdem.physics.forces import compute_forces
    from jaxdem.physics.integrate import sphere_positions

    cfg = sim.config
    h = cfg.dt
    vm = lambda f: jax.vmap(f)  # noqa: E731

    def kd(s, k):
        return vm(lambda s1, b1, p1: st.kick_drift(cfg, s1, b1, p1, h))(s, bodies, params)

    def xs_of(s, k):
        return vm(sphere_positions)(s.pos, s.quat, bodies) + (1e-30 * k)

    def sp(s, k):
        xs = xs_of(s, k)
        return s.replace(time=s.time + 0.0 * xs.sum(axis=(1, 2)))

    def forces(s, k):
        xs = xs_of(s, k)
        blocks = st.contact_blocks(cfg, s.nbr)
        f, t, ht, hr, wht, whr = vm(lambda s1, x1, b1, p1: compute_forces(cfg, s1, x1, b1, p1, h, blocks))(
            s, xs, bodies, params)
        return s.replace(force=f, torque=t, hist_t=ht, hist_r=hr, wall_hist_t=wht, wall_hist_r=whr)

    def rebuild(s, k):
        xs = xs_of(s, k)
        return vm(lambda s1, x1, b1, p1: st.rebuild(cfg, s1, x1, b1, p1))(s, xs, bodies, params)

    def refresh(s, k):
        xs = xs_of(s, k)
        return vm(lambda s1, x1, b1, p1: st.refresh_contacts(cfg, s1, x1, b1, p1))(s, xs, bodies, params)

    def step(s, k):
        return st.batched_step(cfg, s, bodies, params)

    return {"kick_drift": kd, "sphere_positions": sp, "forces": forces, "rebuild": rebuild, "refresh": refresh,
            "step": step}


def _counts(sim, state, params, n_steps, chunk=500):
    """Builds and refreshes per 1000 steps over ``n_steps`` (Simulation.run in chunks)."""
    b0 = int(np.asarray(state.nbr.n_builds).max())
    refreshes = 0
    xc = np.asarray(state.nbr.xc_ref)
    done = 0
    while done < n_steps:
        state = sim.run(state, params, chunk, chunk=chunk)
        done += chunk
        x_new = np.asarray(state.nbr.xc_ref)
        refreshes += int(not np.array_equal(x_new, xc))  # at least one refresh in the chunk (lower bound)
        xc = x_new
    builds = int(np.asarray(state.nbr.n_builds).max()) - b0
    return state, 1000.0 * builds / n_steps


def protocol_profile(preset: str, batch: int) -> dict:
    """The whole protocol (settle, lift, rest) of one batch at the paper optimum, timed chunk by chunk:
    per phase the steps, wall and CPU seconds, Verlet builds, and ms per step."""
    from jaxdem.scenarios.base import run_protocol
    from jaxdem.scenarios.lifted_cylinder import get_preset
    from jaxdem.scenarios.lifted_cylinder.build import build_scenario, phase_protocol

    cfg = get_preset(preset)
    t0 = time.perf_counter()
    scn = build_scenario(cfg, {}, replicates=batch, packing="per_run")
    rows: dict = {}
    advance = scn.advance

    def timed_advance(state, params, k, phase):
        b0 = int(np.asarray(state.nbr.n_builds).max())
        w0, c0 = time.perf_counter(), time.process_time()
        out = advance(state, params, k, phase)
        jax.block_until_ready(out.pos)
        r = rows.setdefault(phase.name, {"steps": 0, "wall_s": 0.0, "cpu_s": 0.0, "builds": 0, "chunks": 0})
        r["steps"] += k
        r["wall_s"] += time.perf_counter() - w0
        r["cpu_s"] += time.process_time() - c0
        r["builds"] += int(np.asarray(out.nbr.n_builds).max()) - b0
        r["chunks"] += 1
        return out

    scn.advance = timed_advance
    t1 = time.perf_counter()
    state, _, _ = run_protocol(scn, phase_protocol(cfg), progress=False)
    for r in rows.values():
        r["ms_per_step"] = 1e3 * r["wall_s"] / max(r["steps"], 1)
        r["builds_per_1000"] = 1e3 * r["builds"] / max(r["steps"], 1)
    c = scn.sim.config
    return {"preset": preset, "batch": batch, "build_s": t1 - t0, "protocol_s": time.perf_counter() - t1,
            "near_pairs_end": int(np.asarray(state.nbr.n_c).max()), "phases": rows,
            "config": {"broad_phase": c.broad_phase, "pair_capacity": c.pair_capacity,
                       "body_pair_capacity": c.body_pair_capacity, "max_per_cell": c.max_per_cell,
                       "grid_shape": list(c.grid_shape)}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="medium")
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--advance", type=int, default=3000, help="settle steps before timing")
    ap.add_argument("--lift", type=int, default=0, help="lift steps after the settle steps, before timing")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--protocol", action="store_true",
                    help="time the whole protocol phase by phase instead of the parts of one step")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if a.protocol:
        res = protocol_profile(a.preset, a.batch)
        print(f"{a.preset}, batch {a.batch}: build {res['build_s']:.1f} s, protocol {res['protocol_s']:.1f} s wall;"
              f" final {res['config']}")
        for name, r in res["phases"].items():
            print(f"  {name:7s} {r['steps']:7d} steps {r['wall_s']:8.1f} s wall {r['cpu_s']:8.1f} s CPU "
                  f"{r['ms_per_step']:6.2f} ms/step {r['builds_per_1000']:6.1f} builds/1000 steps")
        if a.json:
            print(json.dumps(res))
        return

    from jaxdem.scenarios.lifted_cylinder import get_preset
    from jaxdem.scenarios.lifted_cylinder.build import build_scenario
    from jaxdem.simulation import broadcast_params

    cfg = get_preset(a.preset)
    scn = build_scenario(cfg, {}, replicates=a.batch, packing="per_run")
    sim, state, params = scn.sim, scn.state, scn.params
    state, builds_settle = _counts(sim, state, params, a.advance)
    builds_lift = None
    if a.lift:
        p_lift = params.with_wall_velocity(cylinder=0, velocity=(0.0, 0.0, cfg.lift_speed))
        state, builds_lift = _counts(sim, state, p_lift, a.lift)
        params = p_lift
    B = state.pos.shape[0]
    pb = broadcast_params(params, B, sim.dtype)
    bodies = sim.bodies(B)
    c = sim.config
    nbr = state.nbr
    sizes = {"spheres": int(state.nbr.x_ref.shape[1]), "verlet_pairs": int(np.asarray(nbr.n_pairs).max()),
             "pair_capacity": c.pair_capacity, "near_pairs": int(np.asarray(nbr.n_c).max()),
             "near_length": int(state.hist_t.shape[1]), "wall_entries": np.asarray(nbr.wall_n).max(-1).tolist(),
             "wall_capacity": int(nbr.wall_idx.shape[-1]), "max_per_cell": c.max_per_cell,
             "grid_shape": list(c.grid_shape), "dt": c.dt, "contact_block": c.contact_block,
             "builds_per_1000_settle": builds_settle, "builds_per_1000_lift": builds_lift}
    res = {}
    for name, fn in _parts(sim, bodies, pb).items():
        cpu, wall = _timed(fn, state, a.repeats)
        res[name] = {"cpu_ms": 1e3 * cpu, "wall_ms": 1e3 * wall}
    print(f"{a.preset}, batch {B}, after {a.advance} settle + {a.lift} lift steps: "
          + ", ".join(f"{k} {v}" for k, v in sizes.items()))
    print(f"{'part':18s} {'CPU ms':>9s} {'wall ms':>9s}  per copy CPU ms")
    for k, v in res.items():
        print(f"{k:18s} {v['cpu_ms']:9.2f} {v['wall_ms']:9.2f}  {v['cpu_ms'] / B:9.2f}")
    near = max(sizes["near_pairs"], 1)
    print(f"forces per near pair: {1e3 * res['forces']['cpu_ms'] / B / near:.3f} us CPU")
    if a.json:
        print(json.dumps({"preset": a.preset, "batch": B, "sizes": sizes, "parts": res}))


if __name__ == "__main__":
    main()
