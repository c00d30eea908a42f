"""Item 5: elastic frictionless collisions conserve energy; free-space collisions conserve linear
and angular momentum to round-off; a torque-free asymmetric seed conserves L and its energy."""
import numpy as np
import pytest
from dem_helpers import params, spheres

from jaxdem.physics.shapes import green_onion_seed
from jaxdem.simulation import Simulation
from jaxdem.physics.state import Bodies
from jaxdem.physics.walls import make_walls


def _total_energy(sim, st, p):
    e = sim.energies(st, p)
    return e["kinetic"] + e["elastic_normal"]


def test_energy_drift_elastic_frictionless_box(x64):
    h = 3e-3
    planes = [dict(point=s * h * np.eye(3)[k], normal=-s * np.eye(3)[k]) for k in range(3) for s in (1, -1)]
    p = params(walls=make_walls(planes=planes), restitution_pp=1.0, restitution_pw=1.0)
    rng = np.random.default_rng(3)
    x = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * 1.4e-3
    v = rng.normal(0, 0.2, (8, 3))
    sim = Simulation.create(spheres(8, 1e-3), dt=2e-6, domain=((-h,) * 3, (h,) * 3), dtype="float64")
    st = sim.init_state(p, x, velocities=v)
    e0 = _total_energy(sim, st, p)
    st = sim.run(st, p, 10_000, chunk=10_000)
    e1 = _total_energy(sim, st, p)
    assert int(st.nbr.n_builds[0]) > 5
    assert abs(e1[0] / e0[0] - 1) < 0.005, (e0, e1)


@pytest.fixture(scope="module")
def free_seeds(x64):
    """Four seeds in free space. Copy 0: they collide (friction, damping, CDT rolling: all pair
    forces and torques equal and opposite); copy 1: elastic frictionless collisions; copy 2: far
    apart, spinning torque-free."""
    seed = green_onion_seed()
    bodies = Bodies.from_templates(seed, n=4)
    p = params(restitution_pp=np.array([0.4, 1.0, 1.0]), friction_pp=np.array([0.5, 0.0, 0.0]),
               rolling_friction_pp=np.array([0.2, 0.0, 0.0]))
    rng = np.random.default_rng(7)
    base = np.array([[-1.8, 0, 0], [1.8, 0.3, 0.2], [0, 2.6, -0.3], [0.2, -2.4, 0.4]]) * 1e-3
    far = base * 5
    x = np.stack([base, base, far])
    v = np.stack([-base * 100.0] * 2 + [rng.normal(0, 0.01, (4, 3))])
    w = rng.normal(0, 100.0, (3, 4, 3))
    q = rng.normal(size=(3, 4, 4))
    sim = Simulation.create(bodies, dt=2e-6, domain=((-15e-3,) * 3, (15e-3,) * 3), dtype="float64",
                            rolling_model="cdt")
    st0 = sim.init_state(p, x, quaternions=q, velocities=v, angular_velocities=w)
    st1 = sim.run(st0, p, 2000, chunk=2000)
    return sim, p, bodies, st0, st1


def _momenta(p, bodies, st):
    m = np.asarray(p.particle.density) * np.asarray(bodies.volume)
    pos, vel, L = (np.asarray(a) for a in (st.pos, st.vel, st.angmom))
    lin = (m[None, :, None] * vel).sum(1)
    ang = (np.cross(pos, m[None, :, None] * vel) + L).sum(1)
    return lin, ang


def test_momentum_conserved_in_free_space(free_seeds):
    sim, p, bodies, st0, st1 = free_seeds
    assert int(np.asarray(st1.nbr.n_pairs)[0]) > 0
    l0, a0 = _momenta(p, bodies, st0)
    l1, a1 = _momenta(p, bodies, st1)
    m = float(np.asarray(p.particle.density) * np.asarray(bodies.volume).sum())
    scale_l = m * 0.1
    scale_a = scale_l * 3e-3
    # collisions happened: the kinetic energy of the damped copy dropped
    ke0, ke1 = sim.kinetic_energy(st0, p), sim.kinetic_energy(st1, p)
    assert ke1[0] < 0.95 * ke0[0]
    np.testing.assert_allclose(l1, l0, rtol=0, atol=1e-12 * scale_l)
    np.testing.assert_allclose(a1, a0, rtol=0, atol=1e-12 * scale_a)


def test_elastic_seed_collisions_conserve_energy(free_seeds):
    sim, p, bodies, st0, st1 = free_seeds
    e0, e1 = _total_energy(sim, st0, p), _total_energy(sim, st1, p)
    assert abs(e1[1] / e0[1] - 1) < 0.005


def test_torque_free_asymmetric_seed(free_seeds):
    sim, p, bodies, st0, st1 = free_seeds
    assert int(np.asarray(st1.nbr.n_pairs)[2]) == 0
    L0, L1 = np.asarray(st0.angmom)[2], np.asarray(st1.angmom)[2]
    np.testing.assert_allclose(L1, L0, rtol=1e-13, atol=0)
    e0 = sim.energies(st0, p)["kinetic_rotational"][2]
    e1 = sim.energies(st1, p)["kinetic_rotational"][2]
    assert abs(e1 / e0 - 1) < 1e-6
    # the body really tumbles (asymmetric top): the angular velocity direction changed
    w0 = sim.angular_velocity(st0, p)[2]
    w1 = sim.angular_velocity(st1, p)[2]
    cos = (w0 * w1).sum(-1) / np.linalg.norm(w0, axis=-1) / np.linalg.norm(w1, axis=-1)
    assert np.min(cos) < 0.99
