"""Every node declares every parameter (default, description, range, read-only); in-flight sets are
validated by an on-set callback and applied; h_c has one source (terrain_server). Through the real
parameter services, as `ros2 param describe/set` use them."""

import dataclasses

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from ros_helpers import NO_VERDICT, add, ros_context, spin_until
from std_msgs.msg import Float64MultiArray

from tfnmpc_ros.core.params import SECTIONS
from tfnmpc_ros.nodes import convert as cv
from tfnmpc_ros.nodes.common import parameter_specs
from tfnmpc_ros.nodes.guidance import DYNAMIC, Guidance, GuidanceNodeSettings
from tfnmpc_ros.nodes.sim import Sim, SimNodeSettings
from tfnmpc_ros.nodes.terrain_server import TerrainServer, TerrainServerSettings

pytestmark = pytest.mark.timeout(90)


def call(ex, future, timeout=10.0):
    assert spin_until(ex, future.done, timeout), "parameter service did not answer"
    return future.result()


def test_every_dataclass_field_has_a_description():
    for cls in [*SECTIONS.values(), GuidanceNodeSettings, SimNodeSettings, TerrainServerSettings]:
        for f in dataclasses.fields(cls):
            assert len(f.metadata.get("description", "")) > 10, f"{cls.__name__}.{f.name}"


@pytest.mark.parametrize("cls, settings", [(Guidance, GuidanceNodeSettings), (Sim, SimNodeSettings),
                                           (TerrainServer, TerrainServerSettings)])
def test_describe_shows_every_parameter_with_default_description_range(cls, settings):
    # no flyability verdict: a whole-path optimum the terrain_server would compute (and its teardown wait
    # for) in the background, minutes of CPU on a loaded machine, for nothing this test looks at
    off = NO_VERDICT if cls is TerrainServer else {}
    with ros_context() as (ctx, ex, nodes):
        node = add(ex, nodes, cls(context=ctx, parameters=off))
        client_node = add(ex, nodes, Node("param_client", context=ctx))
        client = AsyncParameterClient(client_node, node.get_name())
        assert spin_until(ex, client.services_are_ready, 10)
        specs = parameter_specs(settings)
        names = [n for n, _d, _m in specs]
        listed = call(ex, client.list_parameters()).result.names
        assert set(names) <= set(listed)
        described = {d.name: d for d in call(ex, client.describe_parameters(names)).descriptors}
        values = call(ex, client.get_parameters(names)).values
        for (name, default, meta), value in zip(specs, values):
            d = described[name]
            assert d.description == meta["description"]
            got = Parameter.from_parameter_msg(type("P", (), {"name": name, "value": value})()).value
            if isinstance(default, tuple):  # NaN entries (e.g. node.map_origin's "unset") compare equal
                same = all(g == v or (g != g and v != v) for g, v in zip(got, default))
                assert len(got) == len(default) and same, name
            else:
                assert got == off.get(name, default), name
            lo, hi = meta["range"]
            if lo is not None:
                r = (d.floating_point_range or d.integer_range)[0]
                assert (r.from_value, r.to_value) == (lo, hi), name
        dynamic = {n for n, d in described.items() if not d.read_only}
        expected = set(DYNAMIC) | {"guidance.clearance_m"} if cls is Guidance else \
            ({"guidance.clearance_m"} if cls is TerrainServer else set())
        assert dynamic == expected


def test_guidance_in_flight_sets_are_validated_and_applied():
    with ros_context() as (ctx, ex, nodes):
        g = add(ex, nodes, Guidance(context=ctx))
        client = AsyncParameterClient(add(ex, nodes, Node("param_setter", context=ctx)), "guidance")
        assert spin_until(ex, client.services_are_ready, 10)

        def set_(name, value):
            return call(ex, client.set_parameters([Parameter(name, value=value)])).results[0]

        r = set_("vehicle.mass_kg", 20.0)
        assert not r.successful and "read-only" in r.reason.lower()
        r = set_("guidance.weight_altitude", -1.0)
        assert not r.successful and "guidance.weight_altitude" in r.reason
        r = set_("guidance.weight_altitude", 1)  # int for a float
        assert not r.successful
        r = set_("guidance.clearance_m", 40.0)
        assert not r.successful and "terrain_server" in r.reason
        assert g.config.guidance.weight_altitude == 1.0
        r = set_("guidance.weight_altitude", 2.5)
        assert r.successful, r.reason
        r = set_("guidance.weight_u1", 0.002)   # a second set while the first solver is being built
        assert r.successful, r.reason
        assert spin_until(ex, lambda: g._pending_ocp is not None and g._pending_ocp[1].weight_u1 == 0.002, 30)
        g._swap_ocp()  # what the next tick does
        assert g.ocp.weight_values["weight_altitude"] == 2.5 and g.config.guidance.weight_altitude == 2.5
        assert g.ocp.weight_values["weight_u1"] == 0.002
        assert g.get_parameter("guidance.weight_altitude").value == 2.5


def test_terrain_server_h_c_in_flight_republishes_the_model():
    with ros_context() as (ctx, ex, nodes):
        add(ex, nodes, TerrainServer(context=ctx, parameters=NO_VERDICT))
        node = add(ex, nodes, Node("h_c_watch", context=ctx))
        models = []
        node.create_subscription(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC,
                                 lambda m: models.append(cv.decode_terrain_model(m)), cv.LATCHED_QOS)
        assert spin_until(ex, lambda: models, 10)
        assert models[-1][1] == 30.0
        client = AsyncParameterClient(node, "terrain_server")
        assert spin_until(ex, client.services_are_ready, 10)
        bad = call(ex, client.set_parameters([Parameter("guidance.clearance_m", value=-5.0)])).results[0]
        assert not bad.successful and "clearance" in bad.reason
        ok = call(ex, client.set_parameters([Parameter("guidance.clearance_m", value=40.0)])).results[0]
        assert ok.successful, ok.reason
        assert spin_until(ex, lambda: models[-1][1] == 40.0, 10)
        assert models[-1][0] == models[0][0]  # same fit, new h_c


def test_recorder_parameters_are_described_and_read_only(tmp_path):
    from tfnmpc_ros.bag.recorder import Recorder, RecorderSettings

    with ros_context() as (ctx, ex, nodes):
        rec = add(ex, nodes, Recorder(context=ctx, output=str(tmp_path / "r.mcap")))
        client = AsyncParameterClient(add(ex, nodes, Node("rec_client", context=ctx)), rec.get_name())
        assert spin_until(ex, client.services_are_ready, 10)
        names = [f.name for f in dataclasses.fields(RecorderSettings)]
        described = call(ex, client.describe_parameters(names)).descriptors
        for f, d in zip(dataclasses.fields(RecorderSettings), described):
            assert d.description == f.metadata["description"] and d.read_only, f.name
        rec.close()


@pytest.mark.parametrize("node, settings", [("guidance", GuidanceNodeSettings), ("sim", SimNodeSettings),
                                            ("terrain_server", TerrainServerSettings)])
def test_shipped_node_settings_equal_the_defaults(node, settings):
    """config/<node>.yaml restates the node.* settings for readers; they must not drift."""
    from pathlib import Path

    from tfnmpc_ros.core.params import read_params_file

    path = Path(__file__).resolve().parents[1] / "config" / f"{node}.yaml"
    own = {k[len("node."):]: v for k, v in read_params_file(path)[node].items() if k.startswith("node.")}
    assert own, path
    for name, value in own.items():
        assert value == getattr(settings(), name), f"{path}: node.{name}"
