"""The native list builds (:func:`jaxdem.physics.native.verlet_pairs`, :func:`~jaxdem.physics.native.near_list`)
build the lists the JAX path builds, entry for entry: the sorted Verlet half list of a real packing of
nine-sphere seeds (float32, the dtype the scenarios run) and of random spheres (float64), the near-contact list
with its gathered histories, and the overflow count; and a short run of seeds gives the same bits both ways."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxdem.physics import native, neighbors, step

pytestmark = pytest.mark.skipif(not native.available(), reason="no C++ compiler / FFI headers for the native kernel")


@pytest.fixture(scope="module")
def tiny_seeds():
    """A tiny lifted-cylinder batch of one copy after 1500 settle steps: (sim, state, params)."""
    from jaxdem.scenarios.lifted_cylinder import get_preset
    from jaxdem.scenarios.lifted_cylinder.build import build_scenario

    scn = build_scenario(get_preset("tiny"), {}, replicates=1, packing="per_run")
    state = scn.sim.run(scn.state, scn.params, 1500)
    return scn.sim, state, scn.params


def _bodies0(sim):
    return jax.tree_util.tree_map(lambda a: a[0], sim.bodies(1))


def _jax_cfg(cfg):
    return dataclasses.replace(cfg, force_kernel="xla")


def test_verlet_pairs_match_the_jax_build_on_seeds(tiny_seeds):
    sim, state, _ = tiny_seeds
    cfg = sim.config
    assert cfg.broad_phase == "bodies" and cfg.force_kernel == "native"
    s0 = jax.tree_util.tree_map(lambda a: a[0], state)
    b0 = _bodies0(sim)
    from jaxdem.physics.integrate import sphere_positions
    xs = sphere_positions(s0.pos, s0.quat, b0)
    i_x, j_x, n_x, _, _ = jax.jit(lambda s, x, b: step._verlet_pairs(_jax_cfg(cfg), s, x, b))(s0, xs, b0)
    i_n, j_n, n_n, mc, nbp = jax.jit(lambda s, x, b: step._verlet_pairs(cfg, s, x, b))(s0, xs, b0)
    assert int(n_x) > 40 and int(n_n) == int(n_x)
    np.testing.assert_array_equal(np.asarray(i_n), np.asarray(i_x))
    np.testing.assert_array_equal(np.asarray(j_n), np.asarray(j_x))
    assert int(mc) == 0 and int(nbp) == 0  # its own grid: nothing to overflow but the pairs


def test_verlet_pairs_match_on_random_spheres_and_count_an_overflow():
    with jax.enable_x64(True):
        rng = np.random.default_rng(7)
        S = 400
        x = jnp.asarray(rng.uniform(0, 6e-3, (S, 3)))
        x = x.at[5].set(jnp.asarray([0.5, -0.3, 0.2]))  # a sphere far away: the grid widens, nothing is lost
        r = jnp.asarray(rng.uniform(2e-4, 4e-4, S))
        body = jnp.asarray(np.arange(S) // 2, jnp.int32)  # pairs of spheres on one body are never listed
        kw = dict(lower=(0.0, 0.0, 0.0), cell_size=2 * 4e-4 + 1e-4, shape=(7, 7, 7), max_per_cell=64, skin=1e-4)
        i_x, j_x, n_x, mc = neighbors.build_pairs(x, r, body, capacity=4000, **kw)
        assert int(mc) <= 64
        i_n, j_n, n_n = native.verlet_pairs(x, r, body, 1e-4, 4000)
        assert int(n_n) == int(n_x) > 200
        np.testing.assert_array_equal(np.asarray(i_n), np.asarray(i_x))
        np.testing.assert_array_equal(np.asarray(j_n), np.asarray(j_x))
        assert not np.any((np.asarray(i_n) // 2 == np.asarray(j_n) // 2)[: int(n_n)])
        small = int(n_x) // 2
        i_s, j_s, n_s = native.verlet_pairs(x, r, body, 1e-4, small)
        assert int(n_s) == int(n_x)  # the true number, so the caller flags the overflow
        np.testing.assert_array_equal(np.asarray(i_s), np.asarray(i_x)[:small])


def test_near_list_matches_the_jax_compaction(tiny_seeds):
    sim, state, params = tiny_seeds
    cfg = sim.config
    assert cfg.contact_skin > 0
    s0 = jax.tree_util.tree_map(lambda a: a[0], state)
    b0 = _bodies0(sim)
    from jaxdem.physics.integrate import sphere_positions
    from jaxdem.simulation import broadcast_params
    prm = jax.tree_util.tree_map(lambda a: a[0], broadcast_params(params, 1, sim.dtype))
    xs = sphere_positions(s0.pos, s0.quat, b0) + 2e-5  # moved a little: a real refresh, not the same list
    xs = xs.at[::7].add(3e-5)
    ref = jax.jit(lambda s, x: step.refresh_contacts(_jax_cfg(cfg), s, x, b0, prm))(s0, xs)
    nat = jax.jit(lambda s, x: step.refresh_contacts(cfg, s, x, b0, prm))(s0, xs)
    assert int(ref.nbr.n_c) > 50 and int(np.sum(np.any(np.asarray(s0.hist_t) != 0, 1))) > 3
    for name in ("c", "ci", "cj", "n_c"):
        np.testing.assert_array_equal(np.asarray(getattr(nat.nbr, name)), np.asarray(getattr(ref.nbr, name)), name)
    np.testing.assert_array_equal(np.asarray(nat.hist_t), np.asarray(ref.hist_t))
    np.testing.assert_array_equal(np.asarray(nat.hist_r), np.asarray(ref.hist_r))


def test_seeds_run_the_same_bits_with_native_or_jax_lists(tiny_seeds, monkeypatch):
    """300 lift steps of the settled tiny batch (Verlet builds and near refreshes included) under the native pair
    kernel, with the native lists and with the JAX lists: the same state bit for bit (the same lists, in the
    same order)."""
    from jaxdem.simulation import broadcast_params

    sim, state, params = tiny_seeds
    cfg = sim.config
    p = params.with_wall_velocity(cylinder=0, velocity=(0.0, 0.0, 0.05))
    pb = broadcast_params(p, 1, sim.dtype)
    bodies = sim.bodies(1)

    def run():  # a new function each call: traced again with the lists as patched now
        loop = lambda s: jax.lax.fori_loop(0, 300, lambda k, c: step.batched_step(cfg, c, bodies, pb), s)  # noqa: E731
        return jax.jit(loop)(state)

    native_run = run()
    monkeypatch.setattr(step, "_native_lists", lambda c: False)
    jax_run = run()
    assert int(native_run.nbr.n_builds[0]) > int(state.nbr.n_builds[0])  # the lift rebuilt the list
    for name in ("pos", "quat", "vel", "angmom", "hist_t", "hist_r"):
        np.testing.assert_array_equal(np.asarray(getattr(native_run, name)), np.asarray(getattr(jax_run, name)), name)
    np.testing.assert_array_equal(np.asarray(native_run.nbr.i), np.asarray(jax_run.nbr.i))


def test_wall_lists_match_the_jax_compaction(tiny_seeds):
    """The wall lists of the tiny batch (plate and cylinder) with the native compaction and the JAX one, with room
    for every candidate and with too little (the true counts, the same first entries)."""
    from jaxdem.physics.integrate import sphere_positions
    from jaxdem.simulation import broadcast_params

    sim, state, params = tiny_seeds
    s0 = jax.tree_util.tree_map(lambda a: a[0], state)
    b0 = _bodies0(sim)
    prm = jax.tree_util.tree_map(lambda a: a[0], broadcast_params(params, 1, sim.dtype))
    xs = sphere_positions(s0.pos, s0.quat, b0)
    S = xs.shape[0]
    for capacity, skin in ((S, 3e-4), (S, 3e-3), (5, 3e-3)):
        args = (prm.walls, s0.wall_offset, xs, b0.sphere_radius, skin, capacity)
        want = neighbors.build_wall_lists(*args)
        got = neighbors.build_wall_lists(*args, compact=native.wall_lists)
        assert int(np.min(np.asarray(want[1]))) > 0
        for a, b in zip(got, want):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert int(np.max(np.asarray(want[1]))) > 5  # the last case overflowed
