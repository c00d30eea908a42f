"""A batch simulated as groups of copies, one after another (``copies_per_program``): the same piles as the
groups run alone, the whole batch's packing seeds and time step, one Dataset (tiny, ~4 piles)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from jaxdem.scenarios.lifted_cylinder import get_preset, packing_seeds, simulate_repose, time_step
from jaxdem.scenarios.lifted_cylinder.run import copy_groups

MU = [0.3, 0.6]


@pytest.fixture(scope="module")
def grouped():
    return simulate_repose({"friction_pp": MU}, preset="tiny", replicates=2, seed=5, run_ids=np.array([3, 7]),
                           packing="per_run", measure_image=False, progress=False, copies_per_program=1)


def test_copy_groups_cover_every_copy_once():
    groups = copy_groups(5, 3, 2)
    copies = [(r, i) for r, idx in groups for i in idx]
    assert sorted(copies) == [(r, i) for r in range(3) for i in range(5)]
    assert max(len(idx) for _, idx in groups) == 2


def test_groups_keep_the_batch_seeds_and_time_step(grouped):
    ds = grouped
    assert ds.sizes["run"] == 2 and ds.sizes["replicate"] == 2
    assert list(ds["run"].values) == [3, 7] and list(ds["replicate"].values) == [0, 1]
    seeds = np.asarray(packing_seeds(np.array([3, 7]), 2, seed=5, packing="per_run")).reshape(2, 2)
    assert (ds["packing_seed"].values == seeds).all()
    assert ds.attrs["dt"] == pytest.approx(time_step(get_preset("tiny"), {"friction_pp": np.array(MU)}))
    assert ds.attrs["copies_per_program"] == 1
    assert json.loads(ds.attrs["random_seeds"]) == sorted(seeds.ravel().tolist())
    assert list(ds["friction_pp"].values) == MU
    # a 24-seed pile need not come to rest within tiny's rest time; the angle is measured either way
    assert np.isfinite(ds["repose_angle"].values).all() and ds["at_rest"].dtype == bool
    # the discharge curve of a copy at rest before the last copy is continued, not NaN
    assert np.isfinite(ds["discharge_fraction"].values).all()


def test_each_group_is_the_pile_it_makes_alone(grouped):
    """Run 7, replicate 1 alone (its seed, the batch's dt): bit for bit the grouped pile; the batch's per-run
    times are the latest of the run's groups, its CPU time their sum."""
    ds = grouped
    alone = simulate_repose({"friction_pp": [MU[1]]}, preset="tiny", replicates=1, seed=6, run_ids=np.array([7]),
                            packing="per_run", measure_image=False, progress=False, dt=ds.attrs["dt"])
    assert int(alone["packing_seed"][0, 0]) == int(ds["packing_seed"].sel(run=7, replicate=1))
    np.testing.assert_array_equal(alone["final_sphere_position"].values[0, 0],
                                  ds["final_sphere_position"].sel(run=7, replicate=1).values)
    assert float(alone["repose_angle"][0, 0]) == float(ds["repose_angle"].sel(run=7, replicate=1))
    # the rest criterion of a group is the pile's own: at rest (or not) and its final energy as alone
    assert bool(alone["at_rest"][0, 0]) == bool(ds["at_rest"].sel(run=7, replicate=1))
    assert float(alone["final_kinetic_energy"][0, 0]) == float(ds["final_kinetic_energy"].sel(run=7, replicate=1))
    assert alone.attrs["force_kernel"] == ds.attrs["force_kernel"]
    assert float(ds["simulated_time"].sel(run=7)) >= float(alone["simulated_time"][0])
    assert float(ds["cpu_seconds"].sel(run=7)) > 0
    assert ds.attrs["batch_cpu_seconds"] == pytest.approx(float(ds["cpu_seconds"].sum()))


def test_bad_copies_per_program():
    with pytest.raises(ValueError, match="copies_per_program=0"):
        simulate_repose({}, preset="tiny", replicates=2, copies_per_program=0, progress=False)
    with pytest.raises(ValueError, match="return_state"):
        simulate_repose({}, preset="tiny", replicates=2, copies_per_program=1, return_state=True, progress=False)
    with pytest.raises(ValueError, match="'auto'"):
        simulate_repose({}, preset="tiny", replicates=2, copies_per_program="fast", progress=False)


def test_auto_copies_per_program_is_one_pile_at_a_time_on_a_cpu(monkeypatch):
    """The default ``"auto"``: one copy per program where JAX runs on the CPU and the pile has >= 1000 seeds;
    the whole batch for smaller piles, on an accelerator or with ``return_state``; explicit values as given."""
    import jax

    from jaxdem.scenarios.lifted_cylinder.run import AUTO_GROUPS_MIN_SEEDS, resolve_copies_per_program

    big, small = get_preset("medium"), get_preset("reduced")
    assert small.n_seeds < AUTO_GROUPS_MIN_SEEDS <= big.n_seeds
    assert resolve_copies_per_program(3, big) == 3 and resolve_copies_per_program(None, big) is None
    monkeypatch.setattr(jax, "default_backend", lambda: "cpu")
    assert resolve_copies_per_program("auto", big) == 1
    assert resolve_copies_per_program("auto", small) is None
    assert resolve_copies_per_program("auto", big, return_state=True) is None
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert resolve_copies_per_program("auto", big) is None


@pytest.mark.parametrize("argv, msg", [(["--copies-per-program", "0"], "allowed >= 1"),
                                       (["--copies-per-program", "1", "--engine", "liggghts"], "--engine jaxdem")])
def test_cli_refuses_bad_copies_per_program(argv, msg, capsys):
    from inference.cli import main

    assert main(["simulate", "--preset", "tiny", "--quiet", *argv]) == 2
    assert msg in capsys.readouterr().err
