"""Parameter dataclasses and ROS params-file loading: defaults, overrides, and errors that name the value."""

import textwrap

import pytest

from tfnmpc_ros.core.params import (
    Config,
    ConfigError,
    GuidanceParams,
    TerrainParams,
    VehicleParams,
    load_config,
)


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_defaults_are_the_papers_tables():
    v, g = VehicleParams(), GuidanceParams()
    assert (v.mass_kg, v.nominal_speed_mps, v.nominal_drag_n, v.nominal_lift_n) == (18.7, 25.0, 22.9, 172.6)
    assert (v.rear_thrust_max_n, v.front_thrust_max_n, v.min_speed_mps) == (75.0, 45.0, 22.0)
    assert (g.step_s, g.horizon_steps, g.clearance_m) == (0.1, 20, 30.0)
    assert (g.weight_speed, g.weight_altitude, g.weight_u1, g.weight_u2) == (0.01, 1.0, 0.0016, 0.0016)
    t = TerrainParams()
    assert (t.num_samples, t.order) == (31, 31)


def test_yaml_overrides_and_later_file_wins(tmp_path):
    a = write(tmp_path, "a.yaml", """
        /**:
          ros__parameters:
            vehicle:
              mass_kg: 20.0
            guidance.horizon_steps: 10
        """)
    b = write(tmp_path, "b.yaml", """
        guidance:
          ros__parameters:
            use_sim_time: true
            node:
              rate_hz: 10.0
            guidance:
              horizon_steps: 15
        """)
    cfg = load_config([a, b])
    assert cfg.vehicle.mass_kg == 20.0
    assert cfg.guidance.horizon_steps == 15
    assert cfg.guidance.clearance_m == 30.0
    assert cfg.base_dir == tmp_path


@pytest.mark.parametrize("body, match", [
    ("vehicle.mass_kg: 20", r"vehicle.mass_kg must be a float \(write 20.0"),
    ("vehicle.masss_kg: 20.0", r"unknown parameter vehicle.masss_kg \(did you mean vehicle.mass_kg\?\)"),
    ("vehicel.mass_kg: 20.0", r"unknown parameter 'vehicel.mass_kg' \(did you mean vehicle.mass_kg\?\)"),
    ("guidance.horizon_steps: 2.5", "guidance.horizon_steps must be int"),
    ("guidance.horizon_steps: 0", r"guidance.horizon_steps = 0 is outside its range \[1, 1000\]"),
    ("vehicle.mass_kg: -1.0", r"vehicle.mass_kg = -1.0 is outside its range \(0.0, 10000.0\]"),
    ("vehicle.mass_kg: 0.0", r"vehicle.mass_kg = 0.0 is outside its range \(0.0, 10000.0\]"),  # strict bound
    ("vehicle.mass_kg: .nan", r"vehicle.mass_kg = nan is outside its range"),
    ("guidance.clearance_m: 20000.0", r"guidance.clearance_m = 20000.0 is outside its range \(0.0, 10000.0\]"),
    ("vehicle.rear_thrust_max_n: -5.0", "vehicle.rear_thrust_min_n .* must be <"),
    ("guidance.solver: magic", "guidance.solver must be one of"),
    ("terrain.waypoints: [1.0, 2.0, 3.0]", "terrain.waypoints must hold at least two x, y pairs"),
    ("terrain.waypoints: [1, 2, 3, 4]", "terrain.waypoints must be a list of floats"),
    ("terrain.order: -1", r"terrain.order = -1 is outside its range \[0, 1000\]"),
    ("terrain.num_samples: 1", r"terrain.num_samples = 1 is outside its range \[2, 100000\]"),
])
def test_bad_values_name_file_and_parameter(tmp_path, body, match):
    p = write(tmp_path, "bad.yaml", f"/**:\n  ros__parameters:\n    {body}\n")
    with pytest.raises(ConfigError, match=match) as err:
        load_config([p])
    assert "bad.yaml" in str(err.value)


def test_an_error_names_the_file_that_holds_the_value_of_several(tmp_path):
    """As `tfnmpc survey` merges five files: the message names the one with the bad key or value."""
    files = [write(tmp_path, f"f{i}.yaml", f"/**:\n  ros__parameters:\n    guidance.weight_u{1 + i % 2}: 0.5\n")
             for i in range(4)]
    typo = write(tmp_path, "typo.yaml", "/**:\n  ros__parameters:\n    guidance:\n      min_clearence_m: 5.0\n")
    with pytest.raises(ConfigError) as err:
        load_config(files[:2] + [typo] + files[2:])
    assert str(err.value).startswith(f"{typo}: unknown parameter guidance.min_clearence_m")
    assert "did you mean guidance.min_clearance_m?" in str(err.value)
    far = write(tmp_path, "far.yaml", "/**:\n  ros__parameters:\n    guidance:\n      clearance_m: 20000.0\n")
    with pytest.raises(ConfigError) as err:
        load_config(files[:3] + [far] + files[3:])
    assert str(err.value).startswith(f"{far}: guidance.clearance_m = 20000.0 is outside its range")


def test_declared_ranges_hold_for_every_way_a_section_is_made():
    """Code that builds a section (dataclasses.replace, a constructor) meets the same ranges as a file."""
    import dataclasses

    with pytest.raises(ConfigError, match=r"guidance.clearance_m = 20000.0 is outside its range"):
        GuidanceParams(clearance_m=20000.0)
    with pytest.raises(ConfigError, match=r"terrain.check_spacing_m = 0.0 is outside its range \(0.0"):
        dataclasses.replace(TerrainParams(), check_spacing_m=0.0)
    assert GuidanceParams(clearance_m=10000.0).clearance_m == 10000.0  # the closed end is allowed


def test_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="missing.yaml: cannot read"):
        load_config([tmp_path / "missing.yaml"])
    p = write(tmp_path, "broken.yaml", "a: [1, 2\n")
    with pytest.raises(ConfigError, match="broken.yaml: not valid YAML"):
        load_config([p])
    p = write(tmp_path, "flat.yaml", "vehicle.mass_kg: 1.0\n")
    with pytest.raises(ConfigError, match="flat.yaml: entry 'vehicle.mass_kg' must hold exactly one key"):
        load_config([p])


def test_config_from_flat_rejects_unknown_section():
    with pytest.raises(ConfigError, match="unknown parameter 'foo'"):
        Config.from_flat({"foo": 1.0})
    with pytest.raises(ConfigError, match="vehicle.min_speed_mps .* exceeds"):
        Config.from_flat({"vehicle.min_speed_mps": 30.0})


def test_shipped_config_files_keep_the_papers_values():
    """config/*.yaml may restate values for readers, but must not drift from the dataclass defaults."""
    from pathlib import Path

    cfg_dir = Path(__file__).resolve().parents[1] / "config"
    files = [cfg_dir / f for f in ("vehicle.yaml", "terrain_server.yaml", "guidance.yaml", "sim.yaml")]
    cfg = load_config(files)
    default = Config()
    assert (cfg.vehicle, cfg.guidance, cfg.terrain, cfg.sim) == (
        default.vehicle, default.guidance, default.terrain, default.sim)
