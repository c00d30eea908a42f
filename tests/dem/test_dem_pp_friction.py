"""Seed-seed (particle-particle) Coulomb friction: an oblique sliding collision of two spheres.

With a large tangential speed the contact slides throughout, so the tangential impulse is the friction
coefficient times the normal impulse: |dv_t| = mu_pp |dv_n| for each sphere. ``friction_pp`` must set it
and ``friction_pw`` (seed-steel) must not."""
import numpy as np
import pytest
from dem_helpers import params, spheres

from jaxdem.simulation import Simulation


@pytest.fixture(scope="module")
def oblique(x64):
    """Impulse increments of sphere 0, split along the instantaneous contact normal (the normal turns a
    little as the spheres slide past each other)."""
    mu_pp = np.array([0.2, 0.5, 0.5])
    mu_pw = np.array([0.9, 0.0, 0.9])
    p = params(friction_pp=mu_pp, friction_pw=mu_pw, restitution_pp=0.9, youngs_modulus=1e7)
    sim = Simulation.create(spheres(2), dt=2e-7, domain=((-1e-2,) * 3, (1e-2,) * 3), dtype="float64")
    vn, vt = 0.05, 0.3
    x = np.array([[-1.0005e-3, 0.0, 0.0], [1.0005e-3, 0.0, 0.0]])
    v = np.array([[vn, vt, 0.0], [-vn, -vt, 0.0]])
    st = sim.init_state(p, x, velocities=v, batch=3)
    rec = [(np.asarray(st.pos).copy(), np.asarray(st.vel).copy())]
    st = sim.run(st, p, 3000, chunk=10, callback=lambda s: rec.append((np.asarray(s.pos), np.asarray(s.vel))))
    pos = np.array([r[0] for r in rec])  # (T, B, 2, 3)
    vel = np.array([r[1] for r in rec])
    n = pos[:, :, 1] - pos[:, :, 0]
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    nm = 0.5 * (n[1:] + n[:-1])  # normal in the middle of each interval
    dv = np.diff(vel[:, :, 0], axis=0)  # velocity increments of sphere 0 (mass cancels)
    jn = -np.einsum("tbi,tbi->tb", dv, nm)  # pushed away from sphere 1: positive
    jt = np.linalg.norm(dv + jn[..., None] * nm, axis=-1)
    gap = np.linalg.norm(pos[-1, :, 1] - pos[-1, :, 0], axis=-1) - 2e-3
    return dict(mu=mu_pp, jn=jn.sum(0), jt=jt.sum(0), gap=gap, dv_total=vel[-1, :, 0] - v[0])


def test_sliding_collision_tangential_impulse_is_mu_pp_times_normal(oblique):
    mu = oblique["mu"]
    assert np.all(oblique["gap"] > 0)  # the spheres separated again
    # bounced: more normal impulse than stopping the approach (v_n = 0.05 m/s) takes; less than (1 + e) v_n
    # because sliding past each other turns the normal and separates the spheres early
    assert np.all((oblique["jn"] > 0.05) & (oblique["jn"] < 0.095))
    np.testing.assert_allclose(oblique["jt"] / oblique["jn"], mu, rtol=0.03)
    # seed-steel friction does not enter a seed-seed contact
    np.testing.assert_allclose(oblique["dv_total"][1], oblique["dv_total"][2], rtol=1e-9, atol=1e-12)
