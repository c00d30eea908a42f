import warnings

import numpy as np
import pytest

warnings.filterwarnings("ignore", category=FutureWarning, module="arviz")

NAMES = ("friction_pw", "friction_pp", "rolling_friction_pp")


@pytest.fixture(scope="session")
def bbd_arrays():
    from surrogate.paper_data import bbd_factors, load_table5_bbd

    ds = load_table5_bbd()
    f = bbd_factors(ds)
    X = np.column_stack([ds[n].values for n in NAMES])
    return X, ds["repose_angle"].values, f


@pytest.fixture(scope="session")
def paper_gp(bbd_arrays):
    from surrogate.gp import fit_gp

    X, y, f = bbd_arrays
    return fit_gp(X, y, [a.low for a in f], [a.high for a in f], NAMES, seed=0, n_restarts=2, units="degree")


@pytest.fixture(scope="session")
def paper_rsm(bbd_arrays):
    from surrogate.rsm import fit_quadratic

    X, y, f = bbd_arrays
    return fit_quadratic(X, y, f, response="repose_angle")


@pytest.fixture(scope="session")
def paper_section(tmp_path_factory):
    """The demcal-reproduce section, computed once (about 15-40 s)."""
    from inference.paper.bayes import paper_comparison

    out = tmp_path_factory.mktemp("bayes")
    md = paper_comparison(out, seed=0)
    return md, out
