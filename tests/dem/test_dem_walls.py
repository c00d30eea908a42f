"""Wall kinds: cylinders with any axis and a spin about it (the omega x r term in the wall velocity)."""
import jax.numpy as jnp
import numpy as np
import pytest
from dem_helpers import params, spheres

from jaxdem.physics.walls import WALL_KINDS, cylinder, make_walls, wall_geometry
from jaxdem.simulation import Simulation


def _geometry(spec, x, r):
    cyl = cylinder.make([spec])
    return [np.asarray(a)[0, 0] for a in cylinder.geometry(cyl, jnp.zeros((1, 3)), jnp.asarray(x)[None, None],
                                                             jnp.full((1, 1), r))]


def test_vertical_frame_is_exactly_the_identity(x64):
    frame = cylinder.axis_frame(jnp.array([[0.0, 0.0, 1.0]]))
    np.testing.assert_array_equal(np.asarray(frame)[0], np.eye(3))


@pytest.mark.parametrize("axis", [(1.0, 0.0, 0.0), (0.0, 1.0, 1.0), (-0.3, 0.5, -0.8)])
def test_tilted_cylinder_is_the_vertical_one_rotated(x64, axis):
    """The overlap is the vertical cylinder's at the same axial and radial coordinates; the normal and
    the point are rotated with it."""
    a = np.asarray(axis) / np.linalg.norm(axis)
    e1 = np.cross(a, [0.3, 0.7, 0.1])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    R = np.stack([e1, e2, a], axis=1)  # body (vertical cylinder) -> world
    c = np.array([1e-3, -2e-3, 0.5e-3])
    spec = dict(center=(0, 0, 0), radius=5e-3, height=10e-3)
    for local in ([4e-3, 0, 2e-3], [0, -5.5e-3, 9.9e-3], [3e-3, 2e-3, -0.6e-3]):  # wall, outside, bottom rim
        d0, n0, _ = _geometry(spec, local, 1.5e-3)
        d1, n1, _ = _geometry(dict(spec, center=c, axis=tuple(a)), c + R @ np.asarray(local), 1.5e-3)
        assert d1 == pytest.approx(d0, abs=1e-15)
        np.testing.assert_allclose(n1, R @ n0, atol=1e-12)


def test_spin_gives_the_surface_velocity_at_the_contact_point(x64):
    """Sphere inside a vertical cylinder spinning at 10 rad/s: the contact point is the middle of the
    overlap (x = 5.25 mm), the wall velocity there spin x r plus the translation."""
    spec = dict(center=(0, 0, 0), radius=5e-3, height=10e-3, spin=10.0, velocity=(0, 0, 0.1))
    d, n, v = _geometry(spec, [4e-3, 0, 2e-3], 1.5e-3)
    assert d == pytest.approx(0.5e-3, rel=1e-12)
    np.testing.assert_allclose(n, [-1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(v, [0, 10.0 * 5.25e-3, 0.1], rtol=1e-12)


def test_registry_and_make_walls():
    assert list(WALL_KINDS) == ["plane", "cylinder"]  # the order along the wall axis
    w = make_walls(planes=[dict(point=(0, 0, 0), normal=(0, 0, 2))],
                   cylinders=[dict(center=(0, 0, 0), radius=1.0, height=1.0, axis=(0, 0, 3))])
    assert w.n_walls == 2 and w.planes.normal.tolist() == [[0, 0, 1]] and w.cylinders.axis.tolist() == [[0, 0, 1]]
    d, _, _ = wall_geometry(w, jnp.zeros((2, 3)), jnp.array([[0.5, 0.0, 0.1]]), jnp.array([0.2]))
    np.testing.assert_allclose(np.asarray(d)[:, 0], [0.1, -0.3], atol=1e-6)
    with pytest.raises(ValueError, match="unknown wall kind"):
        make_walls(boxes=[{}])
    with pytest.raises(ValueError, match="axis"):
        make_walls(cylinders=[dict(center=(0, 0, 0), radius=1.0, height=1.0, axis=(0, 0, 0))])


def test_spinning_cylinder_drags_a_sphere_pressed_on_it(x64):
    """A sphere pressed onto the inside of a vertical cylinder (a radial 'gravity') is dragged along the
    surface by friction when the cylinder spins, and stays put when it does not."""
    walls = make_walls(cylinders=[dict(center=(0, 0, -5e-3), radius=4e-3, height=10e-3)])
    p = params(walls=walls, gravity=(9.81, 0.0, 0.0), friction_pw=0.5)
    sim = Simulation.create(spheres(1), dt=1e-6, domain=((-5e-3,) * 3, (5e-3,) * 3), dtype="float64")
    st0 = sim.init_state(p, np.array([[3e-3 - 1e-8, 0.0, 0.0]]))
    spin = p.with_wall_velocity(cylinder=0, spin=np.array(20.0))
    still = sim.run(st0, p, n_steps=2000, chunk=2000)
    spun = sim.run(st0, spin, n_steps=2000, chunk=2000)
    assert abs(float(still.vel[0, 0, 1])) < 1e-9
    v = float(spun.vel[0, 0, 1])
    assert v > 1e-3  # along the surface velocity (+y at x = +4 mm for a positive spin about +z)
    assert v < 20.0 * 4e-3  # not faster than the wall
