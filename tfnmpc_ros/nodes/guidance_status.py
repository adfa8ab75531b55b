"""The guidance node's status values that need no node: a solve's diagnostic values (diag_keys.Guidance)
and what a clock jump calls for."""

from __future__ import annotations

from rclpy.clock import ClockChange

from . import diag_keys as dk

G = dk.Guidance


def clock_event(jump) -> str | None:
    """What a clock jump calls for: a reset after a clock-source switch or a backward jump, else None."""
    change = getattr(jump, "clock_change", None)
    if change is None and isinstance(jump, dict):
        change = jump.get("clock_change")
    delta = getattr(jump, "delta", None)
    if delta is None and isinstance(jump, dict):
        delta = jump.get("delta")
    delta_ns = getattr(delta, "nanoseconds", delta) or 0
    if change in (ClockChange.ROS_TIME_ACTIVATED, ClockChange.ROS_TIME_DEACTIVATED):
        return f"clock source changed ({ClockChange(change).name})"
    if delta_ns < 0:
        return f"clock jumped back by {-delta_ns * 1e-9:.3f} s"
    return None


def solve_values(sol, stamp: int, age_s: float, warm: bool, solves: int, leg_state=None) -> dict:
    """The diagnostic values of one solve (sol None: the solver raised)."""
    values = {G.STAMP_NS: stamp, G.STATE_AGE_S: age_s, G.START: "warm" if warm else "cold", G.SOLVES: solves}
    if leg_state is not None:
        values.update({G.CROSS_TRACK_M: leg_state.cross_track_m, G.CROSS_SPEED_MPS: leg_state.cross_speed_mps})
    if sol is not None:
        values.update({G.SOLVE_TIME_MS: sol.solve_time_s * 1e3, G.STATUS: sol.status, G.ITERATIONS: sol.iterations,
                       G.COST: sol.cost, G.FLOOR_SLACK_MAX_M: sol.floor_slack_max_m,
                       G.SPEED_SLACK_MAX_MPS: sol.speed_slack_max_mps})
    else:
        values[G.STATUS] = "solver_raised"
    return values
