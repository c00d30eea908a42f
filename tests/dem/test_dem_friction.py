"""Items 3-4: a seed on an inclined steel plane (stick below the friction angle, slide above it
with a = g (sin a - mu cos a)); a sphere rolling with constant-torque rolling friction."""
import numpy as np
import pytest
from dem_helpers import params

from jaxdem.physics.shapes import green_onion_seed, sphere
from jaxdem.simulation import Simulation
from jaxdem.physics.state import Bodies
from jaxdem.physics.walls import make_walls

G = 9.81


@pytest.fixture(scope="module")
def incline(x64):
    """Two seeds lying side by side on a plane; copy 0: 20 deg, mu 0.5 (sticks, tan 20 = 0.36);
    copy 1: 30 deg, mu 0.3 (slides). The incline is a tilted gravity vector; the neighbour list
    is rebuilt every 50 steps."""
    seed = green_onion_seed()
    bodies = Bodies.from_templates(seed, n=2)
    walls = make_walls(planes=[dict(point=(0, 0, 0), normal=(0, 0, 1))])
    ang = np.deg2rad([20.0, 30.0])
    mu = np.array([0.5, 0.3])
    kw = dict(walls=walls, density=1085.0, youngs_modulus=1e6, poisson_ratio=0.3, restitution_pp=0.3,
              friction_pp=0.5, rolling_friction_pp=0.05, restitution_pw=0.3, friction_pw=mu,
              rolling_friction_pw=0.05)
    flat = params(gravity=(0, 0, -G), **kw)
    tilted = params(gravity=np.stack([G * np.sin(ang), 0 * ang, -G * np.cos(ang)], -1), **kw)
    sim = Simulation.create(bodies, dt=4e-5, domain=((-5e-3, -5e-3, -2e-3), (40e-3, 8e-3, 5e-3)),
                            dtype="float64", rebuild_every=50)
    x = np.array([[0, 0, 0.62e-3], [0, 2.03e-3, 0.62e-3]])
    st = sim.init_state(flat, x, batch=2)
    st = sim.run(st, flat, 2500, chunk=2500)  # settle on the horizontal plane (0.1 s)
    x0, t0 = np.asarray(st.pos)[:, :, 0].copy(), np.asarray(st.time).copy()
    builds0 = np.asarray(st.nbr.n_builds).copy()
    rec = []
    st = sim.run(st, tilted, 12500, chunk=500,
                 callback=lambda s: rec.append((np.asarray(s.time) - t0, np.asarray(s.pos)[:, :, 0] - x0)))
    t = np.array([r[0] for r in rec])
    dx = np.array([r[1] for r in rec])
    return dict(t=t, dx=dx, ang=ang, mu=mu, seed=seed, builds=np.asarray(st.nbr.n_builds) - builds0,
                n_pairs=np.asarray(st.nbr.n_pairs))


def test_seed_sticks_below_friction_angle(incline):
    size = incline["seed"].extent[0]
    assert incline["builds"][0] >= 200  # rebuilds happened during the 0.5 s
    assert incline["n_pairs"][0] >= 1  # the two seeds are neighbours: pair history is carried
    assert np.abs(incline["dx"][:, 0]).max() < 0.01 * size, np.abs(incline["dx"][:, 0]).max() / size


def test_seed_slides_above_friction_angle(incline):
    t, dx = incline["t"][:, 1], incline["dx"][:, 1]
    a, mu = incline["ang"][1], incline["mu"][1]
    ref = G * (np.sin(a) - mu * np.cos(a))
    m = t > 0.05
    for k in range(2):
        acc = 2 * np.polyfit(t[m], dx[m, k], 2)[0]
        print("sliding acceleration", acc, "analytic", ref)
        assert abs(acc / ref - 1) < 0.03, (acc, ref)


@pytest.fixture(scope="module")
def rolling(x64):
    """A sphere (r = 1 mm) rolling without slip on a plane at v0 = 0.1 m/s, EDEM rolling model."""
    r, v0 = 1e-3, 0.1
    mu_r = np.array([0.1, 0.2])
    walls = make_walls(planes=[dict(point=(0, 0, 0), normal=(0, 0, 1))])
    p = params(walls=walls, gravity=(0, 0, -G), youngs_modulus=1e7, friction_pw=0.5, restitution_pw=0.5,
               rolling_friction_pw=mu_r)
    sim = Simulation.create(Bodies.from_templates(sphere(r), n=1), dt=2e-5,
                            domain=((-5e-3, -5e-3, -2e-3), (30e-3, 5e-3, 5e-3)), dtype="float64",
                            rolling_model="edem")
    m = 1000 * 4 / 3 * np.pi * r**3
    e_w = float(1 / ((1 - 0.09) / 1e7 + (1 - 0.09) / 2e11))
    delta = (3 * m * G / (4 * e_w * np.sqrt(r))) ** (2 / 3)
    st = sim.init_state(p, np.array([[0, 0, r - delta]]), velocities=np.array([[v0, 0, 0]]),
                        angular_velocities=np.array([[0, v0 / r, 0]]), batch=2)
    st = sim.run(st, p, 8000, chunk=8000)
    return dict(x=np.asarray(st.pos)[:, 0, 0], v=np.asarray(st.vel)[:, 0, 0], mu_r=mu_r, v0=v0)


def test_rolling_stopping_distance(rolling):
    # no slip: m a = F_t, I a / r = -r F_t - mu_r m g r  =>  a = -5/7 mu_r g;  d = v0^2 / (2 |a|)
    ref = rolling["v0"] ** 2 / (2 * 5 / 7 * rolling["mu_r"] * G)
    assert np.all(np.abs(rolling["v"]) < 1e-3)
    print("stopping distance", rolling["x"], "analytic", ref)
    np.testing.assert_allclose(rolling["x"], ref, rtol=0.05)
