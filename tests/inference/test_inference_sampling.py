"""run_emcee: the stopping rule is judged on exactly the draws that are returned, all ensembles sample
further until it holds, and a truly short run is reported unconverged with what to change.

Checked over several seeds: a verdict must not be a knife-edge that moves with the random stream."""
import numpy as np
import pytest

from inference.calibration import run_emcee


def _gauss(mu, sd):
    mu, sd = np.asarray(mu, float), np.asarray(sd, float)

    def log_prob(x):
        x = np.atleast_2d(x)
        lp = -0.5 * np.sum(((x - mu) / sd) ** 2, axis=1)
        inside = np.all((x > mu - 6 * sd) & (x < mu + 6 * sd), axis=1)
        return np.where(inside, lp, -np.inf)

    def init(rng, n):
        return mu + sd * rng.uniform(-1, 1, size=(n, mu.size))

    return log_prob, init


def _rule_holds_on_returned_draws(run, tau_factor=50.0):
    kept_steps = int(run.n_steps[0] - run.burn_in[0])
    assert np.all(run.n_steps == run.n_steps[0]) and np.all(run.burn_in == run.burn_in[0])
    assert kept_steps >= tau_factor * run.tau.max()
    assert np.all(run.rhat < run.settings["rhat_max"])
    assert np.all(run.ess_bulk >= run.settings["ess_min"])
    # the returned draws are the kept steps, thinned
    assert run.samples.shape[2] == len(range(kept_steps - 1, -1, -run.thin))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_converged_verdict_holds_on_what_is_kept(seed):
    log_prob, init = _gauss([0.3, 0.5, 0.1], [0.02, 0.05, 0.01])
    run = run_emcee(log_prob, init, ("a", "b", "c"), n_walkers=24, n_ensembles=3, seed=seed, max_steps=8000)
    assert run.converged, run.messages
    assert run.messages == []
    _rule_holds_on_returned_draws(run)
    flat = run.flat()
    assert flat.mean(0) == pytest.approx([0.3, 0.5, 0.1], abs=0.01)
    assert flat.std(0) == pytest.approx([0.02, 0.05, 0.01], rel=0.1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_truly_short_run_is_unconverged_and_says_what_to_change(seed):
    log_prob, init = _gauss([0.3, 0.5, 0.1], [0.02, 0.05, 0.01])
    run = run_emcee(log_prob, init, ("a", "b", "c"), n_walkers=24, n_ensembles=2, seed=seed, max_steps=300,
                    check_every=100, min_steps=100)
    assert not run.converged
    text = "; ".join(run.messages)
    assert "chains too short" in text and "tau" in text
    assert "max_steps = 300" in text and "raise max_steps" in text
    assert np.all(run.n_steps == 300)


def test_ensembles_sample_further_when_the_common_cut_fails():
    # a posterior with a slow direction: the first check cannot pass, every ensemble goes on together
    log_prob, init = _gauss([0.0, 0.0], [1.0, 0.01])
    run = run_emcee(log_prob, init, ("x", "y"), n_walkers=16, n_ensembles=2, seed=7, max_steps=20000,
                    check_every=200, min_steps=200, moves="stretch")
    assert run.converged, run.messages
    assert run.n_steps[0] > 400  # more than the minimum of two checks
    _rule_holds_on_returned_draws(run)


def test_same_seed_same_draws():
    log_prob, init = _gauss([0.3], [0.05])
    a = run_emcee(log_prob, init, ("a",), n_walkers=8, n_ensembles=2, seed=3, max_steps=2000)
    b = run_emcee(log_prob, init, ("a",), n_walkers=8, n_ensembles=2, seed=3, max_steps=2000)
    assert np.array_equal(a.samples, b.samples) and a.converged == b.converged
