"""Worked example (issue #18): a contact model is added by registering it, and by nothing else.

The test registers two normal models itself and runs them through ``Simulation`` unchanged:

- ``none``, the null model: no normal force, so spheres pass through each other and through walls;
- ``hooke``, a linear spring F = k d with its OWN parameter ``normal_stiffness`` (N/m), which
  ``Params.create`` then takes as ``normal_stiffness_pp`` / ``normal_stiffness_pw`` and batches like
  any other parameter; ``energies`` uses the model's own elastic energy k d^2 / 2.

The same ``register`` exists in ``jaxdem.physics.contact.tangential`` and ``.rolling``.
"""
import jax.numpy as jnp
import numpy as np
import pytest
from dem_helpers import box, params, spheres

from jaxdem.physics.contact import NormalForce, normal
from jaxdem.physics.walls import make_walls
from jaxdem.simulation import Simulation


def none_force(c, p):
    """No normal force (elastic, total, stiffness all zero)."""
    zero = jnp.zeros_like(c.delta)
    return NormalForce(zero, zero, zero)


def none_energy(delta, r_eff, p):
    return jnp.zeros_like(delta)


def hooke_force(c, p):
    """Linear spring without damping: F = k delta, secant stiffness k."""
    k = p.extra["normal_stiffness"]
    fn = k * c.delta
    return NormalForce(fn, fn, k + jnp.zeros_like(c.delta))


def hooke_energy(delta, r_eff, p):
    return 0.5 * p.extra["normal_stiffness"] * delta**2


@pytest.fixture
def registered():
    normal.register("none", none_force, none_energy)
    normal.register("hooke", hooke_force, hooke_energy, parameters={"normal_stiffness": None})
    yield
    for name in ("none", "hooke"):
        normal.NORMAL_REGISTRY.pop(name)


PLATE = dict(point=(0, 0, 0), normal=(0, 0, 1))


def test_none_model_lets_spheres_pass_through(x64, registered):
    """Two overlapping spheres approaching each other and one sinking into the plate keep their
    velocities: free flight, the contacts found but without force."""
    p = params(walls=make_walls(planes=[PLATE]))
    sim = Simulation.create(spheres(3), dt=2e-6, domain=box(6e-3), dtype="float64", normal_model="none")
    x0 = np.array([[-0.9e-3, 0, 3e-3], [0.9e-3, 0, 3e-3], [-3.5e-3, 0, 0.9e-3]])
    v0 = np.array([[0.1, 0, 0], [-0.1, 0, 0], [0, 0, -0.1]])
    st = sim.init_state(p, x0, velocities=v0)
    assert int(st.nbr.n_pairs[0]) == 1
    st = sim.run(st, p, n_steps=2000, chunk=1000)
    t = float(st.time[0])
    np.testing.assert_allclose(np.asarray(st.pos)[0], x0 + v0 * t, rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.asarray(st.vel)[0], v0, rtol=0, atol=1e-15)
    assert float(sim.energies(st, p)["elastic_normal"][0]) == 0.0


def test_model_with_its_own_parameter(x64, registered):
    """A sphere pressed into the plate and two pressed onto each other: the body forces are k d with the
    model's own, batched parameter; the elastic energy is the model's."""
    p = params(walls=make_walls(planes=[PLATE]), normal_stiffness_pp=np.array([1e3, 2e3]), normal_stiffness_pw=5e2)
    sim = Simulation.create(spheres(3), dt=2e-6, domain=box(6e-3), dtype="float64", normal_model="hooke",
                            pair_capacity=8, max_per_cell=8)
    d_w, d_p = 2e-6, 3e-6
    x = np.array([[0, 0, 1e-3 - d_w], [3e-3, 0, 3e-3], [3e-3, 2e-3 - d_p, 3e-3]])
    st = sim.init_state(p, x)
    f = np.asarray(st.force)
    np.testing.assert_allclose(f[:, 0, 2], 5e2 * d_w, rtol=1e-9)
    np.testing.assert_allclose(f[:, 2, 1], np.array([1e3, 2e3]) * d_p, rtol=1e-9)
    np.testing.assert_allclose(f[:, 1, 1], -f[:, 2, 1], rtol=1e-12)
    e = sim.energies(st, p)["elastic_normal"]
    np.testing.assert_allclose(e, 0.5 * 5e2 * d_w**2 + 0.5 * np.array([1e3, 2e3]) * d_p**2, rtol=1e-9)
    with pytest.raises(ValueError, match="needs the parameter 'normal_stiffness'"):
        sim.init_state(params(walls=make_walls(planes=[PLATE])), x)
