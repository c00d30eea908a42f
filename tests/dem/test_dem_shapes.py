"""Item 6: clump mass and inertia against Monte Carlo integration of the union of spheres; the
nine-sphere seed template's size and mass beside the measured values."""
import numpy as np
import pytest

from jaxdem.physics.shapes import ClumpTemplate, green_onion_seed, monte_carlo_mass_properties, size_scales, \
    union_mass_properties


@pytest.mark.parametrize("which", ["seed", "random"])
def test_union_mass_properties_vs_monte_carlo(which):
    if which == "seed":
        t = green_onion_seed()
        c, r = t.offsets, t.radii
    else:
        rng = np.random.default_rng(11)
        c = rng.normal(0, 0.6e-3, (5, 3))
        r = rng.uniform(0.4e-3, 0.9e-3, 5)
    v, com, inertia = union_mass_properties(c, r)
    vm, comm, im = monte_carlo_mass_properties(c, r, n_samples=1_500_000, seed=2)
    assert abs(v / vm - 1) < 0.01
    size = r.max()
    np.testing.assert_allclose(com, comm, atol=0.01 * size)
    np.testing.assert_allclose(inertia, im, atol=0.01 * np.abs(im).max())
    # union, not sum: overlapping spheres have less volume than the sum of their volumes
    assert v < (4 / 3 * np.pi * r**3).sum() * 0.99


def test_template_is_principal_and_centred():
    rng = np.random.default_rng(5)
    c = rng.normal(0, 0.5e-3, (4, 3)) + 1e-3
    t = ClumpTemplate.from_spheres(c, np.full(4, 0.5e-3))
    v, com, inertia = union_mass_properties(t.offsets, t.radii)
    np.testing.assert_allclose(com, 0, atol=2e-5 * 0.5e-3)  # grid integration error
    np.testing.assert_allclose(inertia, np.diag(t.inertia), atol=1e-4 * t.inertia.max())
    assert abs(v / t.volume - 1) < 1e-5


def test_green_onion_seed_size_and_mass():
    t = green_onion_seed()
    assert t.n_spheres == 9
    np.testing.assert_allclose(t.extent, (3.08e-3, 2.02e-3, 1.23e-3), rtol=1e-6)
    mass_mg = t.mass(1085.0) * 1e6
    print(f"seed template: volume {t.volume * 1e9:.4f} mm^3, mass {mass_mg:.4f} mg (measured 2.49 mg)")
    assert abs(mass_mg - 2.49) < 0.01  # measured 1000-seed mass 2.49 g (Tao et al. 2023)
    s = size_scales(2000, sd=0.05, lower=0.85, upper=1.15, seed=4)
    assert s.min() >= 0.85 and s.max() <= 1.15 and abs(s.mean() - 1) < 0.005
    np.testing.assert_array_equal(s, size_scales(2000, sd=0.05, lower=0.85, upper=1.15, seed=4))
