"""Rolling-resistance models: one registry, one signature, names derived from it."""
import inspect

import jax.numpy as jnp
import numpy as np
import pytest

from jaxdem.physics import contact
from jaxdem.simulation import ROLLING_MODELS, Config


def _args(wall=False):
    w_i = jnp.array([[0.0, 3.0, 0.0]])
    w_j = None if wall else jnp.array([[0.0, -1.0, 0.0]])
    arm_i = jnp.array([[0.0, 0.0, 1e-3]])
    arm_j = None if wall else jnp.array([[0.0, 0.0, -2e-3]])
    return dict(mu_r=jnp.array([0.1]), fn=jnp.array([2.0]), fn_el=jnp.array([1.5]), kn=jnp.array([1e4]),
                r_eff=jnp.array([5e-4]), arm_i=arm_i, arm_j=arm_j, w_i=w_i, w_j=w_j,
                n=jnp.array([[0.0, 0.0, -1.0]]), hist=jnp.zeros((1, 3)), dt=1e-6, omega_reg=0.1)


def test_names_derive_from_the_registry():
    assert ROLLING_MODELS == tuple(contact.ROLLING_REGISTRY)
    assert set(ROLLING_MODELS) == {"edem", "cdt", "epsd", "none"}
    with pytest.raises(ValueError, match="rolling_model='bogus'"):
        Config(dt=1e-6, skin=1e-4, cell_size=1e-3, grid_lower=(0, 0, 0), grid_shape=(1, 1, 1), max_per_cell=1,
               pair_capacity=1, rolling_model="bogus")


def test_one_signature():
    sigs = {name: list(inspect.signature(f).parameters) for name, f in contact.ROLLING_REGISTRY.items()}
    first = next(iter(sigs.values()))
    assert all(s == first for s in sigs.values()), sigs


@pytest.mark.parametrize("wall", [False, True])
def test_models(wall):
    a = _args(wall)
    ti, tj, h = contact.ROLLING_REGISTRY["none"](**a)
    assert not np.any(np.asarray(ti)) and not np.any(np.asarray(tj)) and h is a["hist"]
    ti, tj, _ = contact.ROLLING_REGISTRY["edem"](**a)
    # |M| = mu_r F_n R_i on i, against i's own spin (+y -> torque along -y)
    assert float(ti[0, 1]) == pytest.approx(-0.1 * 2.0 * 1e-3, rel=1e-5)
    assert float(tj[0, 1]) == (0.0 if wall else pytest.approx(+0.1 * 2.0 * 2e-3, rel=1e-5))
    ti, tj, _ = contact.ROLLING_REGISTRY["cdt"](**a)
    assert float(ti[0, 1]) == pytest.approx(-0.1 * 1.5 * 5e-4, rel=1e-5)
    np.testing.assert_allclose(np.asarray(tj), -np.asarray(ti))
    ti, tj, h = contact.ROLLING_REGISTRY["epsd"](**a)
    w_rel = 3.0 if wall else 4.0
    kr = 2.25 * 1e4 * 0.1**2 * 5e-4**2
    assert float(h[0, 1]) == pytest.approx(-kr * w_rel * 1e-6, rel=1e-5)  # spring below the cap
    np.testing.assert_allclose(np.asarray(ti), np.asarray(h))
