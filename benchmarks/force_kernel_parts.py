"""Where the near-contact force kernel's time goes (a benchmark, not a test): ``compute_forces`` of one
copy, CPU ms per call, with one part replaced at a time: the full kernel; the gathers and the scatter
only (no contact arithmetic); contiguous rows instead of the gathers; a sum instead of the scatter.
The state is built as ``profile_step.py`` builds it (``advance`` settle then ``lift`` lift steps).

    taskset -c 0 python benchmarks/force_kernel_parts.py [preset=medium] [advance=3000] [lift=2000]
"""
import os
import sys

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import profile_step as ps  # noqa: E402
from jaxdem.physics import forces as F  # noqa: E402
from jaxdem.scenarios.lifted_cylinder import get_preset  # noqa: E402
from jaxdem.scenarios.lifted_cylinder.build import build_scenario  # noqa: E402
from jaxdem.simulation import broadcast_params  # noqa: E402

preset = sys.argv[1] if len(sys.argv) > 1 else "medium"
adv = int(sys.argv[2]) if len(sys.argv) > 2 else 3000
lift = int(sys.argv[3]) if len(sys.argv) > 3 else 2000

cfg = get_preset(preset)
scn = build_scenario(cfg, {}, replicates=1, packing="per_run")
sim, state, params = scn.sim, scn.state, scn.params
state, _ = ps._counts(sim, state, params, adv)
if lift:
    params = params.with_wall_velocity(cylinder=0, velocity=(0.0, 0.0, cfg.lift_speed))
    state, _ = ps._counts(sim, state, params, lift)
B = 1
pb = broadcast_params(params, B, sim.dtype)
bodies = sim.bodies(B)
print("near pairs", int(np.asarray(state.nbr.n_c).max()), "verlet", int(np.asarray(state.nbr.n_pairs).max()),
      "wall", np.asarray(state.nbr.wall_n).max(-1).tolist(), flush=True)
orig_pc = F.pair_contacts
orig_pcr = F.pair_contacts_from_rows
orig_seg = jax.ops.segment_sum

def pc_nokernel(cfg, table, i, j, valid, ht, hr, params, dt):
    a, b = table[i][:, :6], table[j][:, :6]
    rows = jnp.concatenate([a * valid[:, None], b], 0)
    return rows, jnp.concatenate([table[i][:, 14], table[j][:, 14]]).astype(jnp.int32), ht + a[:, :3], hr

def pc_nogather(cfg, table, i, j, valid, ht, hr, params, dt):
    ti = jax.lax.dynamic_slice_in_dim(table, jnp.minimum(i[0], table.shape[0] - i.shape[0]), i.shape[0])
    tj = jax.lax.dynamic_slice_in_dim(table, jnp.minimum(j[0], table.shape[0] - i.shape[0]), i.shape[0])
    return orig_pcr(cfg, ti, tj, valid, ht, hr, params, dt)

def seg_none(rows, seg, n):
    return jnp.zeros((n, rows.shape[1]), rows.dtype) + rows.sum(0)

variants = {
    "full": (orig_pc, orig_seg),
    "no_kernel (gather+scatter)": (pc_nokernel, orig_seg),
    "no_gather (contiguous rows)": (pc_nogather, orig_seg),
    "no_scatter (sum)": (orig_pc, seg_none),
    "full again": (orig_pc, orig_seg),
}
n_spheres = int(np.shape(bodies.sphere_radius)[-1])
block = F.contact_block_size(sim.config, int(state.nbr.i.shape[-1]))
if n_spheres < block:  # contiguous rows of a block cannot come from a smaller table
    print(f"no_gather skipped: a block of {block} rows is longer than the table of {n_spheres} spheres", flush=True)
    del variants["no_gather (contiguous rows)"]
res = {}
for name, (pc, seg) in variants.items():
    F.pair_contacts = pc
    jax.ops.segment_sum = seg
    fn = ps._parts(sim, bodies, pb)["forces"]
    cpu, wall = ps._timed(fn, state, 7)
    res[name] = 1e3 * cpu
    print(f"{name:32s} {1e3*cpu:8.3f} ms CPU  {1e3*wall:8.3f} ms wall", flush=True)
F.pair_contacts = orig_pc
jax.ops.segment_sum = orig_seg
for name in ("kick_drift", "sphere_positions", "step"):
    cpu, wall = ps._timed(ps._parts(sim, bodies, pb)[name], state, 7)
    print(f"{name:32s} {1e3*cpu:8.3f} ms CPU", flush=True)
