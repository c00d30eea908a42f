"""The contact model of the lifted-cylinder test is configuration: ReposeConfig.rolling_model and
limit_normal_force reach the compiled Simulation, are part of its cache key and are recorded."""
import pytest

from jaxdem.scenarios.lifted_cylinder.config import get_preset
from jaxdem.scenarios.lifted_cylinder import build_scenario, phase_protocol
from jaxdem.simulation import ROLLING_MODELS


def test_rolling_model_is_validated_against_the_registry():
    assert get_preset("tiny").rolling_model == "edem" and get_preset("tiny").limit_normal_force is False
    for name in ROLLING_MODELS:
        assert get_preset("tiny", rolling_model=name).rolling_model == name
    with pytest.raises(ValueError, match=r"rolling_model='epsd3' is out of range: allowed one of \('edem'"):
        get_preset("tiny", rolling_model="epsd3")
    with pytest.raises(ValueError, match="rolling_omega_reg=0.0 is out of range"):
        get_preset("tiny", rolling_omega_reg=0.0)
    with pytest.raises(ValueError, match="limit_normal_force"):
        get_preset("tiny", limit_normal_force="yes")


def test_contact_model_reaches_the_simulation_and_its_cache_key():
    edem = build_scenario(get_preset("tiny"))
    cdt = build_scenario(get_preset("tiny", rolling_model="cdt", limit_normal_force=True))
    assert edem.sim.config.rolling_model == "edem" and edem.sim.config.limit_normal_force is False
    assert cdt.sim.config.rolling_model == "cdt" and cdt.sim.config.limit_normal_force is True
    assert cdt.sim is not edem.sim
    # a Simulation per batch; the same configuration gets the same compiled program from the one cache
    again = build_scenario(get_preset("tiny"))
    assert again.sim is not edem.sim and again.sim.config == edem.sim.config
    assert again.sim._chunk_fn() is edem.sim._chunk_fn() and cdt.sim._chunk_fn() is not edem.sim._chunk_fn()


def test_phase_protocol_is_data():
    cfg = get_preset("tiny")
    phases = phase_protocol(cfg)
    assert [p.name for p in phases] == ["settle", "lift", "rest"]
    assert phases[0].duration == cfg.settle_time and phases[2].duration == cfg.rest_time
    assert phases[1].duration is None and phases[1].cylinder_speed == cfg.lift_speed
    assert [p.stop_at_rest for p in phases] == [True, False, True]
