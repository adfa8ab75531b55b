"""The run verdict (core/mission/outcome.py) on what the guidance controls: a command outside its bounds
and a flight below h_min fail with messages naming the bound, its limit, the value and where; V_T beyond
its soft limit within the tolerance is a note, further beyond a failure; the windy real-airframe run
passes on the thrusts the guidance commanded."""

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from tfnmpc_ros.app.cli import write_outputs
from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
from tfnmpc_ros.core.mission.metrics import metrics_for_run
from tfnmpc_ros.core.mission.outcome import SPEED_TOLERANCE_MPS, excursions, failures, speed_warning
from tfnmpc_ros.core.params import Config, load_config
from tfnmpc_ros.core.terrain.floor import floor_for_fit
from tfnmpc_ros.core.terrain.profile import fit_from_params
from tfnmpc_ros.core.vehicle.exact_limits import ExactThrustLimits

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"


@pytest.fixture(scope="module")
def fit():
    return fit_from_params(Config().terrain)


def _envelope(config: Config) -> Config:
    return config.replace(guidance=dataclasses.replace(config.guidance, model="envelope"))


def test_a_run_that_commands_a_thrust_outside_table_1_exits_1(fit, tmp_path, capsys):
    """A controller asking T_R = 80 N (Table 1: at most 75 N) of the rotors: the thrusts recorded where
    the command is made are outside, whatever the vehicle then does."""
    cfg = _envelope(Config())
    lim = ExactThrustLimits(cfg.vehicle, cfg.aero)

    def controller(t, x):
        return lim.pseudo_controls(x, [80.0, 20.0]), None

    log = run_closed_loop(cfg, fit.model, controller=controller, end_m=150.0)
    np.testing.assert_allclose(log.thrust_n, np.tile([80.0, 20.0], (len(log.u), 1)), atol=1e-9)
    rc = write_outputs(tmp_path, log, fit, cfg, "closed-loop", figures=False)
    err = capsys.readouterr().err
    assert rc == 1
    assert re.search(r"^FAILED: commanded T_R 80.00 N above its limit 75 N at \d+ m$", err, re.M), err


def test_a_run_below_h_min_exits_1_naming_the_clearance_and_where(fit, tmp_path, capsys):
    """The guidance itself, started 25 m low (5 m above the terrain, h_min 10 m): it climbs, every
    command inside its bounds, and the run still fails for the ticks below h_min."""
    cfg = Config()
    cfg = cfg.replace(sim=dataclasses.replace(cfg.sim, initial_altitude_offset_m=-25.0))
    log = run_closed_loop(cfg, fit.model, floor=floor_for_fit(fit, cfg.terrain), end_m=200.0)
    rc = write_outputs(tmp_path, log, fit, cfg, "closed-loop", figures=False)
    err = capsys.readouterr().err
    m = metrics_for_run(log, fit, cfg)
    assert rc == 1 and m["steps_below_h_min"] > 0 and not m["bound_violated"]
    assert f"FAILED: clearance {m['min_clearance_m']:.2f} m above the DEM below h_min 10 m at " in err, err
    assert f"({m['steps_below_h_min']} ticks below it)" in err


def test_the_windy_real_airframe_run_is_judged_on_what_the_guidance_commanded(fit):
    """truth model + wind + envelope guidance over the first 500 m of the default path (its lowest V_T
    is at 212 m): the thrusts the guidance commanded are inside Table 1's limits, the same command's
    thrusts at the logged gusty true state are not, and V_T's dip below V_min is a note, not a failure."""
    cfg = load_config([CONFIG / "truth_model.yaml", CONFIG / "truth_windy.yaml", CONFIG / "envelope.yaml"])
    log = run_closed_loop(cfg, fit.model, floor=floor_for_fit(fit, cfg.terrain), end_m=500.0)
    lim = ExactThrustLimits(cfg.vehicle, cfg.aero, cfg.truth.pitch_offset_rad)
    excess = np.max(np.maximum(lim.T_lo - log.thrust_n, log.thrust_n - lim.T_hi))
    assert excess <= 1e-6, excess
    at_true_state = np.max(lim.excess(log.x[:len(log.u)], log.u, log.pitch_offset_rad))
    assert at_true_state > 0.1, at_true_state  # what the old metric measured: not a command of the guidance
    m = metrics_for_run(log, fit, cfg)
    assert not m["bound_violated"] and m["max_input_violation_n"] <= 1e-6
    assert 0.0 < m["max_speed_violation_mps"] <= SPEED_TOLERANCE_MPS
    assert failures(m, cfg) == []
    (note,) = excursions(m, cfg)
    assert note.startswith(f"V_T {m['speed_min_mps']:.2f} m/s below V_min 22 m/s at {m['speed_min_at_m']:.0f} m")


def test_v_t_beyond_the_tolerance_fails_and_names_the_limit():
    m = {"reached_end": True, "max_speed_violation_mps": 1.5, "speed_min_mps": 20.5, "speed_min_at_m": 340.0}
    assert failures(m, Config()) == ["V_T 20.50 m/s below V_min 22 m/s at 340 m: beyond the 1 m/s tolerance "
                                     "of the soft speed limits"]
    assert excursions(m, Config()) == []
    assert failures({"reached_end": False, "distance_m": 812.0}, Config(), on=" on leg 2") == [
        "the end of the path was not reached on leg 2 (flown 812 m)"]


def test_a_speed_at_a_limit_warns_before_flight():
    cfg = Config()
    assert speed_warning(cfg, 25.0, "vehicle.nominal_speed_mps") is None
    assert "sits at V_min = 22 m/s" in speed_warning(cfg, 22.5, "the survey's speed_mps")
    env = _envelope(cfg)
    assert "sits at the V_max the guidance plans with, 29.5 m/s" in speed_warning(env, 29.0, "the survey's speed_mps")
    assert speed_warning(cfg, 29.0, "the survey's speed_mps") is None  # the point mass plans with no V_max


def test_v_t_on_its_limit_to_round_off_is_no_excursion():
    m = {"reached_end": True, "max_speed_violation_mps": 7e-15, "speed_min_mps": 22.0, "speed_min_at_m": 59.0}
    assert failures(m, Config()) == [] and excursions(m, Config()) == []
