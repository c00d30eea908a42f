"""Micro-benchmarks of the data-layout choices in jaxdem's contact kernel (XLA CPU or GPU).

    python benchmarks/dem_layout.py [--spheres 14000] [--pairs 60000] [--repeats 3]
    python benchmarks/dem_layout.py --clump-bed [--seeds 256] [--batch 1]

Each case runs a jitted ``fori_loop`` of 10 iterations and reports the best CPU (process) time
per iteration and per pair; CPU time is less sensitive than wall time to other jobs on a shared
machine. Cases:
  gather_rows16        one gather of a packed (S, 16) row per pair end  (used by jaxdem)
  gather_16_scalars    16 separate scalar gathers per pair end
  gather_soa_take      a (16, S) struct-of-arrays table, column gather
  reduce_axis3_sum     jnp.sum(a * b, axis=-1) over the trailing length-3 axis
  reduce_axis3_explicit a[..., 0] * b[..., 0] + ... (used by jaxdem, jaxdem.physics._vec.dot3)
  scatter_two          two segment_sums (pair end i, pair end j)
  scatter_one          one segment_sum of both ends concatenated (used by jaxdem)
  kernel_aos           Hertz-Mindlin + history + EDEM rolling on (P, 3) arrays (used by jaxdem)
  kernel_aos_axis_sums the same with jnp.sum(axis=-1) for the kernel's own dot products
  kernel_soa           the same on component tuples of (P,) arrays (struct of arrays)
``--clump-bed``: nine-sphere seeds settled in a steel cylinder through the public API: sphere-steps
per second of ``Simulation.run`` and the CPU time of integration, forces and one neighbour build.
"""
from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np


def _bench(fn, args, repeats):
    g = jax.jit(lambda *a: jax.lax.fori_loop(0, 10, lambda k, c: fn(*c), a))
    jax.block_until_ready(g(*args))
    best_cpu, best_wall = np.inf, np.inf
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        jax.block_until_ready(g(*args))
        best_wall = min(best_wall, (time.perf_counter() - t0) / 10)
        best_cpu = min(best_cpu, (time.process_time() - c0) / 10)
    return best_cpu, best_wall


def clump_bed(n_seeds=256, batch=1, settle_steps=6000, steps=4000):
    """Seeds settled in an 18 mm cylinder (lying flat in a lattice, then dropped); prints rates."""
    from jaxdem.physics.forces import compute_forces, sphere_positions
    from jaxdem.physics.materials import rayleigh_time_step
    from jaxdem.physics.shapes import green_onion_seed, size_scales
    from jaxdem.physics.step import kick_drift, rebuild
    from jaxdem.simulation import Params, Simulation, broadcast_params
    from jaxdem.physics.state import Bodies
    from jaxdem.physics.walls import make_walls

    R = 9e-3
    bodies = Bodies.from_templates(green_onion_seed(), size_scales(n_seeds, sd=0.05, seed=1))
    walls = make_walls(planes=[dict(point=(0, 0, 0), normal=(0, 0, 1))],
                       cylinders=[dict(center=(0, 0, 0), radius=R, height=60e-3)])
    p = Params.create(density=1085., youngs_modulus=29.8e6, poisson_ratio=0.481, restitution_pp=0.15,
                      friction_pp=0.42, rolling_friction_pp=0.085, restitution_pw=0.39, friction_pw=0.31,
                      rolling_friction_pw=0.11, walls=walls)
    dt = 0.3 * float(rayleigh_time_step(p.particle, bodies.sphere_radius.min()))
    g = np.array([(i, j, k) for k in range(200) for i in range(-2, 3) for j in range(-4, 5)
                  if (i * 3.3) ** 2 + (j * 2.2) ** 2 <= (R * 1e3 - 2) ** 2])[:n_seeds]
    x = g * np.array([3.3e-3, 2.2e-3, 1.35e-3]) + [0, 0, 0.7e-3]
    q = np.tile([1.0, 0, 0, 0], (n_seeds, 1)) + np.random.default_rng(0).normal(0, 0.02, (n_seeds, 4))
    sim = Simulation.create(bodies, dt=dt, domain=((-R - 1e-3, -R - 1e-3, -1e-3), (R + 1e-3, R + 1e-3, 70e-3)))
    st = sim.run(sim.init_state(p, x, quaternions=q, batch=batch), p, settle_steps, chunk=settle_steps)
    b0 = int(st.nbr.n_builds[0])
    t0, c0 = time.perf_counter(), time.process_time()
    st = jax.block_until_ready(sim.run(st, p, steps, chunk=steps))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    S = bodies.n_spheres
    print(f"# clump bed: {n_seeds} seeds ({S} spheres) x batch {batch}, float32, dt {dt:.3g} s, "
          f"{jax.devices()[0].platform}")
    print(f"sphere-steps/s {batch * S * steps / wall:.3g} (wall), {batch * S * steps / cpu:.3g} (per CPU second); "
          f"rebuilds {int(st.nbr.n_builds[0]) - b0} in {steps} steps; pairs {int(np.max(st.nbr.n_pairs))} "
          f"of capacity {sim.config.pair_capacity}; wall list {sim.config.wall_capacity}; "
          f"max_per_cell {sim.config.max_per_cell}")
    cfg, bo, pb = sim.config, sim.bodies(batch), broadcast_params(p, batch, sim.dtype)
    xs = jax.vmap(sphere_positions)(st.pos, st.quat, bo)
    parts = {
        "integration": (lambda s: jax.vmap(lambda s1, b1, p1: kick_drift(cfg, s1, b1, p1, dt))(s, bo, pb), (st,)),
        "forces": (lambda s, x: jax.vmap(lambda s1, x1, b1, p1: compute_forces(cfg, s1, x1, b1, p1))(s, x, bo, pb),
                   (st, xs)),
        "neighbour_build": (lambda s, x: jax.vmap(lambda s1, x1, b1, p1: rebuild(cfg, s1, x1, b1, p1))(
            s, x, bo, pb), (st, xs)),
    }
    for name, (fn, args) in parts.items():
        f = jax.jit(fn)
        jax.block_until_ready(f(*args))
        ts = []
        for _ in range(10):
            c = time.process_time()
            jax.block_until_ready(f(*args))
            ts.append(time.process_time() - c)
        print(f"{name:16s} {np.median(ts) * 1e3:8.3f} ms CPU per call")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spheres", type=int, default=14000)
    ap.add_argument("--pairs", type=int, default=60000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--clump-bed", action="store_true", help="run the clump-bed figure instead")
    ap.add_argument("--seeds", type=int, default=256)
    ap.add_argument("--batch", type=int, default=1)
    a = ap.parse_args(argv)
    if a.clump_bed:
        clump_bed(a.seeds, a.batch)
        return
    S, P = a.spheres, a.pairs
    rng = np.random.default_rng(0)
    i = jnp.asarray(np.sort(rng.integers(0, S, P)).astype(np.int32))
    j = jnp.asarray(rng.integers(0, S, P).astype(np.int32))
    T = jnp.asarray(rng.normal(size=(S, 16)).astype(np.float32))
    V = jnp.asarray(rng.normal(size=(P, 3)).astype(np.float32))
    H = V * 1e-6
    F = jnp.asarray(rng.normal(size=(P, 6)).astype(np.float32))

    from jaxdem.physics.contact import normal, rolling, tangential
    from jaxdem.physics._vec import dot3, norm3

    def nudge(x, y):
        return x + 1e-9 * jnp.mean(y)

    cases = {}
    cases["gather_rows16"] = (lambda T, i, j: (nudge(T, T[i] * T[j]), i, j), (T, i, j))
    cases["gather_16_scalars"] = (
        lambda T, i, j: (nudge(T, sum(T[:, k][i] * T[:, k][j] for k in range(16))), i, j), (T, i, j))
    cases["gather_soa_take"] = (lambda TT, i, j: (nudge(TT, TT[:, i] * TT[:, j]), i, j), (T.T, i, j))
    cases["reduce_axis3_sum"] = (lambda V, W: (nudge(V, jnp.sum(V * W, axis=-1)), W), (V, V + 1))
    cases["reduce_axis3_explicit"] = (lambda V, W: (nudge(V, dot3(V, W)), W), (V, V + 1))
    cases["scatter_two"] = (
        lambda F, i, j: (nudge(F, jax.ops.segment_sum(F, i, S) + jax.ops.segment_sum(-F, j, S)), i, j), (F, i, j))
    cases["scatter_one"] = (
        lambda F, i, j: (nudge(F, jax.ops.segment_sum(jnp.concatenate([F, -F]), jnp.concatenate([i, j]), S)), i, j),
        (F, i, j))

    def kernel_aos(T, H, dot3=dot3, norm3=norm3):
        ti, tj = T[i], T[j]
        d = tj[:, 0:3] - ti[:, 0:3]
        dist = jnp.sqrt(jnp.maximum(dot3(d, d), 1e-30))
        n = d / dist[:, None]
        delta = ti[:, 12] + tj[:, 12] - dist + 2.0
        arm, w = -ti[:, 3:6], ti[:, 9:12]
        vrel = ti[:, 6:9] + jnp.cross(w, arm) - tj[:, 6:9]
        vn = dot3(vrel, n)
        vt = vrel - vn[:, None] * n
        _, fn, _ = normal.hertz_law(delta, vn, 0.5, 1e-6, 1e7, -0.5)
        ft, xi = tangential.mindlin_law(H, n, vt, delta, 0.5, 1e-6, 4e6, -0.5, 0.5, fn, 1e-6)
        tr = rolling.rolling_torque_edem(0.1, fn, norm3(arm), w, 0.1)
        f = -fn[:, None] * n + ft
        t = jnp.cross(arm, f) + tr
        out = jax.ops.segment_sum(jnp.concatenate([jnp.concatenate([f, t], 1), jnp.concatenate([-f, t], 1)]),
                                  jnp.concatenate([i, j]), S)
        return nudge(T, out), xi

    def kernel_soa(T, H):
        d3 = lambda a, b: a[0] * b[0] + a[1] * b[1] + a[2] * b[2]  # noqa: E731
        cr = lambda a, b: (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])  # noqa
        sc = lambda s, a: tuple(s * x for x in a)  # noqa: E731
        ad = lambda a, b: tuple(x + y for x, y in zip(a, b))  # noqa: E731
        sb = lambda a, b: tuple(x - y for x, y in zip(a, b))  # noqa: E731
        ti, tj = T[i].T, T[j].T
        d = sb(tuple(tj[k] for k in range(3)), tuple(ti[k] for k in range(3)))
        dist = jnp.sqrt(jnp.maximum(d3(d, d), 1e-30))
        n = sc(1 / dist, d)
        delta = ti[12] + tj[12] - dist + 2.0
        arm, w = tuple(-ti[3 + k] for k in range(3)), tuple(ti[9 + k] for k in range(3))
        vrel = sb(ad(tuple(ti[6 + k] for k in range(3)), cr(w, arm)), tuple(tj[6 + k] for k in range(3)))
        vn = d3(vrel, n)
        vt = sb(vrel, sc(vn, n))
        dd = jnp.maximum(delta, 0.0)
        sq = jnp.sqrt(0.5 * dd)
        fn = 4 / 3 * 1e7 * sq * dd + 1.8257 * 0.5 * jnp.sqrt(2e7 * sq * 1e-6) * vn
        xo = tuple(H.T[k] for k in range(3))
        xp = sb(xo, sc(d3(xo, n), n))
        ol, pl = jnp.sqrt(d3(xo, xo)), jnp.sqrt(d3(xp, xp))
        xp = sc(jnp.where(pl > 0, ol / jnp.where(pl > 0, pl, 1.0), 0.0), xp)
        x = ad(xp, sc(1e-6, vt))
        st = 8 * 4e6 * sq
        ft = ad(sc(-st, x), sc(-1.8257 * 0.5 * jnp.sqrt(st * 1e-6), vt))
        fl = jnp.sqrt(d3(ft, ft))
        cap = 0.5 * jnp.maximum(fn, 0.0)
        sl = fl > cap
        ft = sc(jnp.where(sl, cap / jnp.where(fl > 0, fl, 1.0), 1.0), ft)
        x = tuple(jnp.where(sl, -a / jnp.where(st > 0, st, 1.0), b) for a, b in zip(ft, x))
        tr = sc(-0.1 * jnp.maximum(fn, 0) * jnp.sqrt(d3(arm, arm)) / jnp.maximum(jnp.sqrt(d3(w, w)), 0.1), w)
        f = ad(sc(-fn, n), ft)
        t = ad(cr(arm, f), tr)
        rows = jnp.concatenate([jnp.stack(f + t, 0), jnp.stack(sc(-1.0, f) + t, 0)], 1).T
        out = jax.ops.segment_sum(rows, jnp.concatenate([i, j]), S)
        return nudge(T, out), jnp.stack(x, 0).T

    cases["kernel_aos"] = (kernel_aos, (T, H))

    def sum_dot(a, b):
        return jnp.sum(a * b, axis=-1)

    cases["kernel_aos_axis_sums"] = (lambda T, H: kernel_aos(T, H, sum_dot, lambda a: jnp.sqrt(sum_dot(a, a))), (T, H))
    cases["kernel_soa"] = (kernel_soa, (T, H))
    print(f"# {jax.devices()[0].platform}, {S} spheres, {P} pairs, float32")
    print(f"{'case':24s} {'cpu ms':>9s} {'wall ms':>9s} {'cpu ns/pair':>12s}")
    for name, (fn, args) in cases.items():
        c, w = _bench(fn, args, a.repeats)
        print(f"{name:24s} {c * 1e3:9.3f} {w * 1e3:9.3f} {c / P * 1e9:12.1f}")


if __name__ == "__main__":
    main()
