"""Diagnostic keys defined once (nodes/diag_keys.py): the live monitor reads the guidance's statuses by
them and names a key a status lacks, instead of filling a silent column."""

from ros_helpers import ros_context

from tfnmpc_ros.nodes import convert as cv
from tfnmpc_ros.nodes import diag_keys as dk
from tfnmpc_ros.nodes.monitor import RunMonitor


def _tick(**drop):
    G = dk.Guidance
    values = {G.STAMP_NS: 100, G.MODE: "plan", G.STATUS: "Solve_Succeeded", G.SOLVES: 3, G.PARAMETER_SET: 0,
              G.NODE: "/guidance", G.PLAN_IN_FORCE: 1, G.SOLVE_TIME_MS: 2.5, G.COMMAND_ADJUSTED: False}
    for key in drop:
        values.pop(key)
    return cv.diagnostic(dk.GUIDANCE, cv.OK, "", values, 100)


def test_the_monitor_reads_the_guidance_by_its_keys_and_names_a_lost_one():
    with ros_context() as (ctx, _ex, nodes):
        monitor = RunMonitor(context=ctx)
        nodes.append(monitor)
        monitor._on_diag(_tick())
        assert monitor.collector.modes == {100: "plan"} and monitor.collector.solve_time_s == {100: 2.5e-3}
        assert monitor.missing_keys == set()
        monitor._on_diag(_tick(parameter_set=None))
        assert monitor.missing_keys == {(dk.GUIDANCE, dk.Guidance.PARAMETER_SET)}
