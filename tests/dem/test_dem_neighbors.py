"""Items 7-8 and the neighbour list: history survives rebuilds (rebuilding every step or by the
skin criterion gives the same run to round-off), capacity overflow is detected and regrown,
and a batch of 4 parameter sets reproduces 4 separate runs."""
import numpy as np
import pytest
from dem_helpers import params

from jaxdem.physics.shapes import green_onion_seed
from jaxdem.simulation import Simulation
from jaxdem.physics.state import Bodies
from jaxdem.physics.walls import make_walls

N_STEPS = 1200
RECORD = {}
DOMAIN = ((-6e-3, -6e-3, -1e-3), (6e-3, 6e-3, 12e-3))


def _setup():
    seed = green_onion_seed()
    bodies = Bodies.from_templates(seed, np.linspace(0.9, 1.1, 10))
    walls = make_walls(planes=[dict(point=(0, 0, 0), normal=(0, 0, 1))],
                       cylinders=[dict(center=(0, 0, 0), radius=5e-3, height=12e-3)])
    p = params(walls=walls, gravity=(0, 0, -9.81), density=1085.0, youngs_modulus=29.8e6, poisson_ratio=0.481,
               restitution_pp=np.array([0.15, 0.3, 0.5, 0.2]), friction_pp=np.array([0.4, 0.6, 0.3, 0.5]),
               rolling_friction_pp=np.array([0.05, 0.1, 0.15, 0.085]), restitution_pw=0.4,
               friction_pw=np.array([0.3, 0.35, 0.28, 0.31]), rolling_friction_pw=0.1)
    rng = np.random.default_rng(0)
    g = np.array([(i, j, k) for k in range(3) for i in (-1, 1) for j in (-1, 1)])[:10]
    x = g * np.array([1.8e-3, 1.8e-3, 3.5e-3]) + np.array([0, 0, 1.8e-3])  # no initial overlaps
    q = rng.normal(size=(10, 4))
    v = rng.normal(0, 0.2, (10, 3)) + np.array([0, 0, -0.5])
    w = rng.normal(0, 50.0, (10, 3))
    return bodies, p, dict(positions=x, quaternions=q, velocities=v, angular_velocities=w)


def _run(sim, p, init, batch=None, n=N_STEPS, chunk=100, record=None):
    st = sim.init_state(p, batch=batch, **init)
    cb = None
    if record is not None:
        def cb(s):
            for name in ("hist_t", "hist_r", "wall_hist_t"):
                record[name] = max(record.get(name, 0.0), float(np.abs(np.asarray(getattr(s, name))).max()))
    return sim.run(st, p, n, chunk=chunk, callback=cb)


@pytest.fixture(scope="module")
def reference(x64):
    bodies, p, init = _setup()
    sim = Simulation.create(bodies, dt=5e-6, domain=DOMAIN, dtype="float64", rolling_model="epsd")
    RECORD.clear()
    st = _run(sim, p, init, record=RECORD)
    return bodies, p, init, sim, st


def _same(a, b, rtol=1e-9):
    for name in ("pos", "vel", "angmom", "quat"):
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        scale = np.abs(y).max()
        np.testing.assert_allclose(x, y, rtol=0, atol=rtol * scale, err_msg=name)


def test_run_has_contacts_and_rebuilds(reference):
    *_, st = reference
    assert np.all(np.asarray(st.nbr.n_pairs) >= 3)
    assert np.all(np.asarray(st.nbr.n_builds) > 3)
    rec = RECORD  # largest history values seen during the run (every 100 steps)
    assert rec["hist_t"] > 0  # tangential springs loaded
    assert rec["hist_r"] > 0  # rolling springs loaded
    assert rec["wall_hist_t"] > 0  # wall springs loaded
    assert not np.any(np.asarray(st.nbr.overflow))


def test_history_survives_rebuilds(reference):
    bodies, p, init, sim, st = reference
    assert sim.config.wall_capacity < bodies.n_spheres  # the reference uses wall candidate lists
    # also: no wall lists (every sphere checked against every wall) instead of per-wall candidates
    every = Simulation.create(bodies, dt=5e-6, domain=DOMAIN, dtype="float64", rolling_model="epsd",
                              rebuild_every=1, wall_capacity=10**6)
    st1 = _run(every, p, init)
    assert np.all(np.asarray(st1.nbr.n_builds) >= N_STEPS)
    assert np.all(np.asarray(st.nbr.n_builds) < N_STEPS / 10)
    _same(st1, st)


def test_near_contact_list_equals_every_verlet_slot(reference):
    """The kernel over the near-contact list (default) gives the run of the kernel over every Verlet
    slot (contact_skin=0), also in blocks of 3 entries (many partial blocks) and with a near skin so
    small that it is refreshed almost every step."""
    bodies, p, init, sim, st = reference
    assert sim.config.contact_skin > 0
    assert np.all(np.asarray(st.nbr.n_c) < np.asarray(st.nbr.n_pairs))  # the near list is the shorter one
    for kw in (dict(contact_skin=0.0), dict(contact_block=3), dict(contact_skin=1e-7, contact_block=5)):
        other = Simulation.create(bodies, dt=5e-6, domain=DOMAIN, dtype="float64", rolling_model="epsd", **kw)
        _same(_run(other, p, init), st)


def test_overflow_is_detected_and_regrown(reference):
    bodies, p, init, sim, st = reference
    small = Simulation.create(bodies, dt=5e-6, domain=DOMAIN, dtype="float64", rolling_model="epsd",
                              pair_capacity=4, max_per_cell=2, wall_capacity=2)
    st2 = _run(small, p, init)
    assert small.config.pair_capacity > 4 and small.config.max_per_cell > 2 and small.config.wall_capacity > 2
    assert not np.any(np.asarray(st2.nbr.overflow))
    _same(st2, st)


def test_batch_equals_separate_runs(reference):
    bodies, p, init, sim, st = reference
    for k in range(4):
        pk = p.replace(pp=type(p.pp)(*(np.asarray(a)[k] for a in (p.pp.restitution, p.pp.friction,
                                                                   p.pp.rolling_friction))),
                       pw=type(p.pw)(p.pw.restitution, np.asarray(p.pw.friction)[k], p.pw.rolling_friction))
        sk = _run(sim, pk, init, batch=1)
        for name in ("pos", "vel", "angmom"):
            x, y = np.asarray(getattr(sk, name))[0], np.asarray(getattr(st, name))[k]
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-9 * np.abs(y).max(), err_msg=f"{name} copy {k}")
    # the copies differ from each other (the parameters matter)
    pos = np.asarray(st.pos)
    assert np.abs(pos[0] - pos[1]).max() > 1e-6


def test_build_pairs_matches_brute_force():
    """The cell-list half list holds exactly the pairs of different bodies within r_i + r_j + skin
    (also with spheres outside the grid box), and the true count is reported on overflow."""
    from jaxdem.physics.neighbors import build_pairs, grid_for_box

    rng = np.random.default_rng(1)
    S = 300
    x = rng.uniform(-4e-3, 4e-3, (S, 3)).astype(np.float32)
    x[:10] *= 2.0  # some spheres outside the grid box
    r = rng.uniform(0.2e-3, 0.4e-3, S).astype(np.float32)
    body = np.repeat(np.arange(S // 3), 3).astype(np.int32)
    skin = 0.1e-3
    cell = 2 * r.max() + skin
    lower, shape = grid_for_box((-4e-3,) * 3, (4e-3,) * 3, cell)
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    ii, jj = np.nonzero((d < r[:, None] + r[None] + skin) & (body[:, None] != body[None]))
    ref = {(a, b) for a, b in zip(ii, jj) if a < b}
    i, j, n, max_cell = build_pairs(x, r, body, lower=lower, cell_size=float(cell), shape=shape,
                                    max_per_cell=64, skin=skin, capacity=4 * len(ref))
    n = int(n)
    assert int(max_cell) <= 64
    got = set(zip(np.asarray(i)[:n].tolist(), np.asarray(j)[:n].tolist()))
    assert n == len(ref) and got == ref
    keys = np.asarray(i)[:n] * S + np.asarray(j)[:n]
    assert np.all(np.diff(keys) > 0)  # sorted by pair key
    _, _, n_small, _ = build_pairs(x, r, body, lower=lower, cell_size=float(cell), shape=shape,
                                   max_per_cell=64, skin=skin, capacity=len(ref) // 2)
    assert int(n_small) == len(ref)  # overflow: the true number is reported


def test_sticky_overflow_always_grows_capacities():
    """An overflow flagged at an earlier build of a chunk whose LAST build fits again must still
    enlarge the capacities: otherwise ``run`` would repeat the chunk with the same sizes forever."""
    bodies, p, init = _setup()
    sim = Simulation.create(bodies, dt=5e-6, domain=DOMAIN, dtype="float32", rolling_model="edem")
    st = sim.init_state(p, **init)
    before = sim.config
    assert int(np.max(np.asarray(st.nbr.n_pairs))) <= before.pair_capacity
    flagged = st.replace(nbr=st.nbr.replace(overflow=np.ones_like(np.asarray(st.nbr.overflow))))
    seen = [before]
    for _ in range(3):  # each repeat of the chunk must change the capacities
        assert sim._grow(flagged)
        assert sim.config != seen[-1]
        seen.append(sim.config)
    after = sim.config
    assert after.pair_capacity > before.pair_capacity
    assert after.max_per_cell > before.max_per_cell
    assert after.wall_capacity > before.wall_capacity
    assert not sim._grow(st)  # no flag: nothing changes
    assert sim.config == after


def _clump_cloud(n=300, seed=1):
    """n nine-sphere seeds at random poses (overlapping) in a 20 x 20 x 12 mm box (float32)."""
    import jax
    import jax.numpy as jnp

    from jaxdem.physics.integrate import sphere_positions
    from jaxdem.physics.shapes import size_scales

    rng = np.random.default_rng(seed)
    b = Bodies.from_templates(green_onion_seed(), size_scales(n, sd=0.05, seed=seed + 1))
    pos = jnp.asarray(rng.random((n, 3)) * np.array([0.02, 0.02, 0.012]), jnp.float32)
    q = rng.normal(size=(n, 4))
    q = jnp.asarray(q / np.linalg.norm(q, axis=1, keepdims=True), jnp.float32)
    bj = jax.tree.map(jnp.asarray, b)
    return b, pos, sphere_positions(pos, q, bj), jnp.asarray(b.sphere_radius, jnp.float32)


@pytest.mark.parametrize("skin", [1e-5, 3e-4, 1e-3])
def test_body_broad_phase_gives_the_sphere_list(skin):
    """The clump-level search (bounding spheres, then the 9 x 9 sphere pairs of each body pair) lists
    exactly the pairs of the sphere-level search, in the same order, and counts an overflow."""
    import jax.numpy as jnp

    from jaxdem.physics import neighbors as nb

    b, pos, xs, r = _clump_cloud()
    box = ((-5e-3,) * 3, (25e-3, 25e-3, 17e-3))
    cell = 2 * float(r.max()) + skin
    lower, shape = nb.grid_for_box(*box, cell)
    i1, j1, n1, _ = nb.build_pairs(xs, r, jnp.asarray(b.sphere_body), lower=lower, cell_size=cell, shape=shape,
                                   max_per_cell=96, skin=skin, capacity=40000)
    rb = nb.body_radii(jnp.asarray(b.sphere_offset, jnp.float32), r, 9)
    cb = 2 * float(rb.max()) + skin * (1 + nb.BODY_SKIN_MARGIN)
    lb, sb = nb.grid_for_box(*box, cb)
    kw = dict(lower=lb, cell_size=cb, shape=sb, max_per_cell=64, skin=skin, body_capacity=20000)
    i2, j2, n2, max_cell, n_bp = nb.build_pairs_by_body(xs, r, pos, rb, capacity=40000, **kw)
    assert int(n1) > 100 and int(n2) == int(n1) and int(max_cell) <= 64 and 0 < int(n_bp) <= 20000
    np.testing.assert_array_equal(np.asarray(i2), np.asarray(i1))
    np.testing.assert_array_equal(np.asarray(j2), np.asarray(j1))
    # too small a capacity: the true count is returned (overflow), every stored pair is a real one
    i3, j3, n3, _, _ = nb.build_pairs_by_body(xs, r, pos, rb, capacity=int(n1) // 2, **kw)
    assert int(n3) == int(n1)
    keys = set((np.asarray(i1) * 10**6 + np.asarray(j1))[: int(n1)].tolist())
    assert set((np.asarray(i3) * 10**6 + np.asarray(j3)).tolist()) <= keys
    # too few body-pair slots: counted too
    _, _, _, _, n_bp_small = nb.build_pairs_by_body(xs, r, pos, rb, capacity=40000,
                                                    **dict(kw, body_capacity=int(n_bp) // 2))
    assert int(n_bp_small) == int(n_bp)


def test_broad_phase_choice_and_body_capacity_regrowth(reference):
    """'auto' picks the body search for clumps and the sphere search for spheres; a too-small body-pair
    capacity is regrown and the run is the same as the sphere search's."""
    from jaxdem.physics.neighbors import uniform_clumps
    from jaxdem.physics.shapes import sphere

    bodies, p, init, sim, st = reference
    assert sim.config.broad_phase == "bodies" and uniform_clumps(bodies.sphere_body) == 9
    balls = Bodies.from_templates(sphere(0.5e-3), n=4)
    assert Simulation.create(balls, dt=1e-6, domain=DOMAIN).config.broad_phase == "spheres"
    assert uniform_clumps(np.array([0, 0, 1, 1, 1])) == 0
    # the JAX build (the native one has its own grid and no body-pair capacity to regrow)
    small = Simulation.create(bodies, dt=5e-6, domain=DOMAIN, dtype="float64", rolling_model="epsd",
                              body_pair_capacity=2, max_per_cell=1, force_kernel="xla")
    st_small = _run(small, p, init)
    assert small.config.body_pair_capacity > 2 and small.config.max_per_cell > 1
    spheres = Simulation.create(bodies, dt=5e-6, domain=DOMAIN, dtype="float64", rolling_model="epsd",
                                broad_phase="spheres", force_kernel="xla")
    st_sph = _run(spheres, p, init)
    _same(st_small, st)
    _same(st_sph, st)
    with pytest.raises(ValueError, match="broad_phase='cells'"):
        Simulation.create(bodies, dt=5e-6, domain=DOMAIN, broad_phase="cells")


def _cond_step(cfg, s, bodies, params, force_rebuild):
    """batched_step as it was written with ``lax.cond`` (the list update before issue #19's while-loop form)."""
    import jax

    from jaxdem.physics import step as stp

    h = jax.numpy.asarray(cfg.dt, s.pos.dtype)
    s, xs = stp._first_half(cfg, s, bodies, params, h)
    need, need_c = stp._lists_due(cfg, s, xs)
    need = need | force_rebuild
    rb = stp._vmapped(stp.rebuild, cfg, xs, bodies, params)
    if cfg.contact_skin > 0:
        rf = stp._vmapped(stp.refresh_contacts, cfg, xs, bodies, params)
        s = jax.lax.cond(need, rb, lambda q: jax.lax.cond(need_c, rf, lambda q1: q1, q), s)
    else:
        s = jax.lax.cond(need, rb, lambda q: q, s)
    return stp._second_half(cfg, s, xs, bodies, params, h)


def test_list_update_loop_is_the_cond_bit_for_bit(reference):
    """The list update as a while loop of 0 or 1 trips (no copy of the state in the steps that need none) is
    the ``lax.cond`` form bit for bit: over 400 steps with Verlet rebuilds and near refreshes, from a forced
    rebuild or not, with and without the near-contact list."""
    import jax

    from jaxdem.physics.step import batched_step
    from jaxdem.simulation import broadcast_params

    bodies, p, init, sim, st = reference
    for s_ in (sim, Simulation.create(bodies, dt=5e-6, domain=DOMAIN, dtype="float64", rolling_model="epsd",
                                      contact_skin=0.0)):
        s0 = s_.run(s_.init_state(p, **init), p, 300)  # a moving bed with contacts
        cfg = s_.config  # sized by init_state
        B = s0.pos.shape[0]
        bb, pb = s_.bodies(B), broadcast_params(p, B, s_.dtype)

        def loop(step):
            return jax.jit(lambda s, n, f: jax.lax.fori_loop(0, n, lambda k, c: step(c, f & (k == 0)), s))

        new = loop(lambda c, f: batched_step(cfg, c, bb, pb, cfg.dt, f))
        old = loop(lambda c, f: _cond_step(cfg, c, bb, pb, f))
        builds0 = np.asarray(s0.nbr.n_builds)
        for n, force in ((1, True), (400, True), (400, False)):
            a, b = old(s0, n, force), new(s0, n, force)
            for (path, x), y in zip(jax.tree_util.tree_leaves_with_path(a), jax.tree.leaves(b)):
                np.testing.assert_array_equal(np.asarray(y), np.asarray(x), err_msg=f"{n} steps {path}")
            assert np.all(np.asarray(b.nbr.n_builds) >= builds0 + (2 if n > 1 else 1))  # rebuilds inside
