"""Bad parameters stop a node at start-up with a message naming the parameter."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from ros_helpers import DOMAIN_ID, ros_context

from tfnmpc_ros.core.params import ConfigError
from tfnmpc_ros.nodes.guidance import Guidance
from tfnmpc_ros.nodes.sim import Sim
from tfnmpc_ros.nodes.terrain_server import TerrainServer

pytestmark = pytest.mark.timeout(60)
ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("cls, params, name", [
    (Guidance, {"vehicle.mass_kg": 5}, "vehicle.mass_kg"),                      # int for a float
    (Sim, {"node.lockstep_timeout_s": 5}, "node.lockstep_timeout_s"),
    (Guidance, {"guidance.horizon_step": 20}, "guidance.horizon_step"),        # unknown key
    (TerrainServer, {"node.bogus": 1.0}, "node.bogus"),
    (Sim, {"wrong_section.x": 1.0}, "wrong_section.x"),
    (Sim, {"node.publish_rate_hz": 30.0}, "node.publish_rate_hz"),             # inconsistent value
    (Guidance, {"vehicle.min_speed_mps": 30.0}, "vehicle.min_speed_mps"),
    (Sim, {"node.mode": "fast"}, "node.mode"),
    (TerrainServer, {"terrain.waypoints": [0.0, 0.0, 1.0, 1.0]}, "terrain.waypoints"),
])
def test_bad_parameter_fails_naming_it(cls, params, name):
    with ros_context() as (ctx, _ex, _nodes):
        with pytest.raises(ConfigError, match=name.replace(".", r"\.")):
            cls(context=ctx, parameters=params)


def test_executable_exits_nonzero_naming_parameter(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT), ROS_DOMAIN_ID=str(DOMAIN_ID))
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    guidance:\n      horizon_steps: 20.0\n")
    proc = subprocess.run([sys.executable, "-m", "tfnmpc_ros.nodes.guidance", "--ros-args",
                           "--params-file", str(bad)], env=env, capture_output=True, text=True, timeout=30,
                          cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "guidance.horizon_steps" in proc.stderr


@pytest.mark.parametrize("name, value", [("guidance.clearance_m", 20000.0),   # above the declared range
                                         ("guidance.clearance_m", 0.0),       # its strict lower bound
                                         ("vehicle.mass_kg", -1.0), ("guidance.horizon_steps", 0)])
def test_a_value_out_of_range_fails_alike_in_tfnmpc_and_in_a_node(tmp_path, name, value):
    """One validation path: the loader of `tfnmpc` and a node's parameters reject the same values with
    the same words (the node's declared descriptor range, or the section's own check for a strict bound)."""
    from tfnmpc_ros.core.params import load_config

    f = tmp_path / "p.yaml"
    f.write_text(f"/**:\n  ros__parameters:\n    {name}: {value!r}\n")
    with pytest.raises(ConfigError) as core:
        load_config([f])
    with ros_context() as (ctx, _ex, _nodes):
        with pytest.raises(ConfigError) as node:
            Guidance(context=ctx, parameters={name: value})
    why = f"{name} = {value!r} is outside its range"
    assert why in str(core.value) and str(core.value).startswith(str(f))
    assert why in str(node.value) and str(node.value).startswith("node guidance: ")


def test_an_unknown_node_parameter_names_the_closest_one():
    with ros_context() as (ctx, _ex, _nodes):
        with pytest.raises(ConfigError, match=r"did you mean guidance\.horizon_steps\?"):
            Guidance(context=ctx, parameters={"guidance.horizon_step": 20})
