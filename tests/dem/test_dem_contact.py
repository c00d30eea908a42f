"""Items 1-2: Hertz force law, equivalent properties, restitution of normal impacts."""
import math

import jax.numpy as jnp
import numpy as np
import pytest
from dem_helpers import box, params, spheres

from jaxdem.physics.contact import normal
from jaxdem.physics.materials import (ContactPair, Material, damping_beta, effective_radius, effective_shear_modulus,
                              effective_youngs_modulus, rayleigh_time_step)
from jaxdem.simulation import Simulation
from jaxdem.physics.walls import make_walls


def test_equivalent_properties_and_hertz_law(x64):
    a = Material(1085.0, 29.8e6, 0.481)
    b = Material(7850.0, 2.0e11, 0.3)
    ga, gb = 29.8e6 / (2 * 1.481), 2.0e11 / 2.6
    e_ref = 1 / ((1 - 0.481**2) / 29.8e6 + (1 - 0.09) / 2.0e11)
    g_ref = 1 / ((2 - 0.481) / ga + (2 - 0.3) / gb)
    assert abs(float(effective_youngs_modulus(a, b)) / e_ref - 1) < 1e-12
    assert abs(float(effective_shear_modulus(a, b)) / g_ref - 1) < 1e-12
    assert abs(effective_radius(1e-3, 2e-3) - 2e-3 / 3) < 1e-18
    delta = jnp.array([1e-7, 1e-6, 1e-5])
    r = 2e-3 / 3
    fn_el, fn, sn = normal.hertz_law(delta, 0.0, r, 1e-6, e_ref, damping_beta(0.5))
    ref = 4 / 3 * e_ref * math.sqrt(r) * np.asarray(delta) ** 1.5
    np.testing.assert_allclose(np.asarray(fn_el), ref, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(fn), ref, rtol=1e-6)  # no damping at v_n = 0
    np.testing.assert_allclose(np.asarray(sn), 2 * e_ref * np.sqrt(r * np.asarray(delta)), rtol=1e-6)
    assert float(damping_beta(1.0)) == 0.0
    le = math.log(0.3)
    assert abs(float(damping_beta(0.3)) - le / math.sqrt(le**2 + math.pi**2)) < 1e-14


def test_static_overlap_force_through_simulation(x64):
    """A sphere pressed into a plane and onto another sphere: the body force is the Hertz force."""
    walls = make_walls(planes=[dict(point=(0, 0, 0), normal=(0, 0, 1))])
    p = params(walls=walls, youngs_modulus=2e7, poisson_ratio=0.25)
    sim = Simulation.create(spheres(3), dt=2e-6, domain=box(6e-3), dtype="float64", pair_capacity=8, max_per_cell=8)
    d_w, d_p = 2e-6, 3e-6
    x = np.array([[0, 0, 1e-3 - d_w], [3e-3, 0, 0.0], [3e-3, 2e-3 - d_p, 0.0]])
    st = sim.init_state(p, x, batch=3)  # batch 3: the same compiled program as the impacts below
    f = np.asarray(st.force)[0]
    e_w = float(effective_youngs_modulus(p.particle, p.wall))
    e_p = float(effective_youngs_modulus(p.particle, p.particle))
    np.testing.assert_allclose(f[0, 2], 4 / 3 * e_w * math.sqrt(1e-3) * d_w**1.5, rtol=1e-6)
    np.testing.assert_allclose(f[2, 1], 4 / 3 * e_p * math.sqrt(0.5e-3) * d_p**1.5, rtol=1e-6)
    np.testing.assert_allclose(f[1, 1], -f[2, 1], rtol=1e-12)


@pytest.fixture(scope="module")
def impacts(x64):
    """Spheres 0-1 collide head-on; sphere 2 hits a plane; one copy per restitution."""
    e = np.array([0.2, 0.5, 0.9])
    walls = make_walls(planes=[dict(point=(-4e-3, 0, 0), normal=(1, 0, 0))])
    p = params(walls=walls, restitution_pp=e, restitution_pw=e)
    sim = Simulation.create(spheres(3), dt=2e-6, domain=box(6e-3), dtype="float64", pair_capacity=8, max_per_cell=8)
    x = np.array([[-1.005e-3, 0, 0], [1.005e-3, 0, 0], [-2.99e-3, 0, 3e-3]])
    v = np.array([[0.1, 0, 0], [-0.1, 0, 0], [-0.2, 0, 0]])
    st = sim.init_state(p, x, velocities=v)
    st = sim.run(st, p, 800, chunk=800)
    return e, np.asarray(st.vel)


def test_restitution_sphere_sphere(impacts):
    e, v = impacts
    e_out = (v[:, 1, 0] - v[:, 0, 0]) / 0.2
    np.testing.assert_allclose(e_out, e, rtol=0.02)


def test_restitution_sphere_plane(impacts):
    e, v = impacts
    np.testing.assert_allclose(v[:, 2, 0] / 0.2, e, rtol=0.02)


def test_validation_names_bad_value():
    with pytest.raises(ValueError, match="friction=-0.1"):
        ContactPair(0.5, -0.1, 0.1)
    with pytest.raises(ValueError, match="restitution=0.0"):
        ContactPair(0.0, 0.3, 0.1)
    with pytest.raises(ValueError, match="poisson_ratio=0.5"):
        Material(1000.0, 1e7, 0.5)
    with pytest.raises(ValueError, match="youngs_modulus"):
        Material(1000.0, -1.0, 0.3)
    with pytest.raises(ValueError, match="density"):
        Material(np.array([1000.0, 0.0]), 1e7, 0.3)


def test_rayleigh_time_step_and_refusal():
    m = Material(1085.0, 29.8e6, 0.481)
    g = 29.8e6 / (2 * 1.481)
    ref = math.pi * 0.6e-3 * math.sqrt(1085 / g) / (0.1631 * 0.481 + 0.8766)
    assert abs(float(rayleigh_time_step(m, 0.6e-3)) / ref - 1) < 1e-12
    assert abs(float(rayleigh_time_step(m, 0.6e-3, 0.2)) / (0.2 * ref) - 1) < 1e-12
    sim = Simulation.create(spheres(1, 0.6e-3), dt=1.01 * ref, domain=box())
    p = params(density=1085.0, youngs_modulus=29.8e6, poisson_ratio=0.481)
    with pytest.raises(ValueError, match="Rayleigh"):
        sim.run(None, p, 1)  # refused before the state is touched
    with pytest.raises(ValueError, match="Rayleigh"):  # any copy of a batch above the limit
        sim.run(None, params(density=1085.0, youngs_modulus=np.array([1e6, 29.8e6]), poisson_ratio=0.481), 1)
    Simulation.create(spheres(1, 0.6e-3), dt=0.99 * ref, domain=box()).check_time_step(p)


def test_restitution_float32_default():
    """The default float32 program gives the same restitution (to 2 %)."""
    e = np.array([0.2, 0.5, 0.9])
    walls = make_walls(planes=[dict(point=(-4e-3, 0, 0), normal=(1, 0, 0))])
    p = params(walls=walls, restitution_pp=e, restitution_pw=e)
    sim = Simulation.create(spheres(3), dt=2e-6, domain=box(6e-3), pair_capacity=8, max_per_cell=8)
    assert sim.config.dtype == "float32"
    x = np.array([[-1.005e-3, 0, 0], [1.005e-3, 0, 0], [-2.99e-3, 0, 3e-3]])
    v = np.array([[0.1, 0, 0], [-0.1, 0, 0], [-0.2, 0, 0]])
    st = sim.run(sim.init_state(p, x, velocities=v), p, 800, chunk=800)
    assert st.vel.dtype == np.float32
    vv = np.asarray(st.vel)
    np.testing.assert_allclose((vv[:, 1, 0] - vv[:, 0, 0]) / 0.2, e, rtol=0.02)
    np.testing.assert_allclose(vv[:, 2, 0] / 0.2, e, rtol=0.02)
