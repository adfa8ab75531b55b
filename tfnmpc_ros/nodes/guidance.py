"""guidance: the NMPC terrain-following guidance law (core GuidanceOCP) as a ROS 2 node.

Subscribes /tfnmpc/state (Odometry along the path, best effort by default so that sensor-data
publishers match) or, with node.state_input = map, /tfnmpc/odometry (Odometry in the map frame, REP 105,
sensor-data QoS), projected onto the terrain model's path by core/mission/leg.py (cross-track distance on the
diagnostics; a state more than node.max_cross_track_m across the path is rejected), and
/tfnmpc/terrain_model (latched; the cosine-series model and the clearance floor of the true DEM in one
message, so both switch together). Ticks every guidance.step_s (dt, 10 Hz by default) on the node
clock, so it follows /clock with use_sim_time. At tick t_k it solves from the latest state and publishes:
  /tfnmpc/command         WrenchStamped  frame tfnmpc_velocity: force.x = u1 (along the velocity),
                                         force.z = u2 (normal to it) (N)
  /tfnmpc/thrust          WrenchStamped  force.x = T_R, force.z = T_F (N)
  /tfnmpc/predicted_path  Path           N+1 predicted states (x = p_x, z = h), good solves only
  /diagnostics            tfnmpc/guidance: mode (nmpc / plan / safe), solve time, status, counters
Lockstep determinism: if the latest state is older than t_k the solve is deferred until a state
stamped >= t_k arrives; once the clock passes t_k + dt/2 it solves with the latest state and counts
it as stale. So in accelerated mode every command comes from the state at exactly t_k, as in the
core closed loop. Until a state and a terrain model are present nothing is published except a
throttled warning and a WARN diagnostic naming what is missing.

Faults (docs/faults.md): a failed or non-finite solve is never published; the node flies the last
good plan while it lasts (core fallback.plan_input), then the safe command (core fallback.safe_command),
and cold starts the next solve. No state for node.max_state_age_s: the safe command from the last state
predicted forward with the commands sent since, ERROR diagnostic. Bad states and out-of-order,
duplicate or future stamps are rejected and counted. A backward clock jump or a use_sim_time switch
resets the tick state and the warm start. Solves go through `self.solve_fn` (tests replace it).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
import dataclasses
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry, Path
from rclpy.clock import Clock, ClockChange, ClockType, JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from ..core.guidance.fallback import (
    choose_command,
    clip_to_bounds,
    predict_state,
    safe_command,
    state_problem,
    usable_solution,
)
from ..core.vehicle.point_mass import thrusts
from ..core.guidance.ocp import GuidanceOCP
from ..core.params import ConfigError, param
from ..core.guidance.plan import path_plan
from ..core.terrain.profile import TerrainModel
from . import convert as cv
from .common import add_dynamic_callback, declare_node_parameters, load_node_config, overrides, run_node

NAME = "guidance"
DIAG_NAME = "tfnmpc/guidance"
RELIABILITIES = ("best_effort", "reliable")
STATE_INPUTS = ("path", "map")
# Applied in flight (a new solver is built in the background and swapped in at a tick).
DYNAMIC = frozenset(f"guidance.{n}" for n in (
    "weight_speed", "weight_altitude", "weight_u1", "weight_u2", "min_clearance_m",
    "floor_weight_l1", "floor_weight_l2", "speed_weight_l1", "speed_weight_l2", "plan_weight_downrange",
    "plan_weight_altitude", "plan_weight_flight_path", "plan_weight_speed", "plan_scale_downrange_m",
    "plan_scale_altitude_m", "plan_scale_speed_mps", "plan_scale_flight_path_rad"))
# Guidance parameters the path plan depends on (a change re-plans).
PLAN_INPUTS = ("min_clearance_m", "weight_speed", "weight_altitude", "weight_u1", "weight_u2",
               "floor_weight_l1", "floor_weight_l2", "speed_weight_l1", "speed_weight_l2")
# Known but changed elsewhere: h_c is terrain_server's parameter and comes with the terrain model.
FOREIGN_DYNAMIC = {"guidance.clearance_m": "h_c is set on terrain_server (its guidance.clearance_m) and "
                                           "reaches the guidance in /tfnmpc/terrain_model"}


@dataclass(frozen=True)
class GuidanceNodeSettings:
    SECTION = "node"
    max_state_age_s: float = param(
        0.3,
        'a state older than this (s of node clock) is not used; the safe command is flown',
        0.01, 60.0)
    max_future_s: float = param(
        0.2,
        'a state stamped more than this (s) ahead of the node clock is rejected',
        0.0, 60.0)
    state_reliability: str = param(
        'best_effort',
        'QoS reliability of the /tfnmpc/state subscription: best_effort (matches every publisher) or '
        'reliable')
    state_input: str = param(
        'path',
        'path: the state along the path on /tfnmpc/state (tfnmpc_path frame); map: nav_msgs/Odometry in the '
        'map frame (REP 105) on /tfnmpc/odometry, projected onto the terrain model\'s path (core/mission/leg.py)')
    max_cross_track_m: float = param(
        50.0,
        'map input: a state farther than this (m) across the path is rejected (not on this path, e.g. '
        'turning to the next leg)', 0.0, 100000.0)
    reset_on_new_terrain: bool = param(True, "cold start the solver after a different terrain model")
    diagnostics_period_s: float = param(1.0, "period of the waiting diagnostic (wall s)", 0.01, 3600.0)
    history_length: int = param(
        6000,
        'commands kept in memory for in-process use (a ring buffer)',
        1, 10000000)

    def __post_init__(self) -> None:
        for name in ("max_state_age_s", "diagnostics_period_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"node.{name} must be a finite number > 0, got {v!r}")
        if not (math.isfinite(self.max_future_s) and self.max_future_s >= 0):
            raise ConfigError(f"node.max_future_s must be finite and >= 0, got {self.max_future_s!r}")
        if self.state_reliability not in RELIABILITIES:
            raise ConfigError(f"node.state_reliability must be one of {RELIABILITIES}, "
                              f"got {self.state_reliability!r}")
        if self.history_length < 1:
            raise ConfigError(f"node.history_length must be >= 1, got {self.history_length}")
        if self.state_input not in STATE_INPUTS:
            raise ConfigError(f"node.state_input must be one of {STATE_INPUTS}, got {self.state_input!r}")
        if not (math.isfinite(self.max_cross_track_m) and self.max_cross_track_m > 0):
            raise ConfigError(f"node.max_cross_track_m must be a finite number > 0, got {self.max_cross_track_m!r}")


class Guidance(Node):
    def __init__(self, *, context=None, parameters: dict | None = None, name: str = NAME, cli_args=None):
        super().__init__(name, context=context, parameter_overrides=overrides(parameters), cli_args=cli_args)
        declare_node_parameters(self, GuidanceNodeSettings, DYNAMIC | set(FOREIGN_DYNAMIC))
        self.config, self.settings = load_node_config(self, GuidanceNodeSettings)
        self.vehicle = self.config.vehicle
        self.ocp = self._build_ocp(self.config.guidance)  # built at start and on weight changes
        self._pending_ocp = None          # (GuidanceOCP, GuidanceParams) built by a set, swapped in at a tick
        self.parameter_updates = 0
        self._set_generation = 0
        self.solve_fn = self._solve_ocp   # test hook: failure injection replaces this callable
        add_dynamic_callback(self, GuidanceNodeSettings, self._on_set)
        self.floor_fn = None              # p_x -> required minimum altitude, for the safe command
        self.dt_ns = cv.s_to_ns(self.config.guidance.step_s)
        self.terrain: TerrainModel | None = None
        self.floor = None  # core.floor.FloorProfile of the current terrain model
        self.path_plan = None  # core.plan.PlanProfile over the current terrain model (guidance.plan_enabled)
        self.clearance_m = self.config.guidance.clearance_m
        self.state: np.ndarray | None = None
        self.state_ns = -(1 << 62)
        self.last_tick = -1          # index k of the last tick handled
        self.warm = False
        self.solves = self.deadline_misses = self.stale_solves = self.missed_ticks = 0
        self.failures = self.plan_commands = self.safe_commands = self.stale_ticks = 0
        self.bad_states = self.rejected_stamps = self.clock_resets = self.off_path_states = 0
        self.leg = None              # core.leg.Leg: the path in the map frame (map input)
        self._map_raw = None         # (r, v, stamp) of the newest map-frame state, for a re-projection
        self.leg_state = None        # core.leg.LegState of the state in use (map input)
        self._new_path = False       # a different path since the last tick: the gap is not missed ticks
        self.commands_published = 0
        self.last_solution = None
        self._plan = None            # (good solution, stamp of its state)
        self._est = None             # (x, stamp, u): dead-reckoning base for the safe command
        self._clock_event: str | None = None
        self._older = None           # newest state rejected as older than the held one
        self.mode = "nmpc"
        n = self.settings.history_length
        self.commands: deque[tuple[int, np.ndarray]] = deque(maxlen=n)  # (stamp_ns, u), in-process use
        self.command_modes: deque[tuple[int, str]] = deque(maxlen=n)

        self.cmd_pub = self.create_publisher(WrenchStamped, cv.COMMAND_TOPIC, cv.STREAM_QOS)
        self.thrust_pub = self.create_publisher(WrenchStamped, cv.THRUST_TOPIC, cv.STREAM_QOS)
        self.pred_pub = self.create_publisher(Path, cv.PREDICTED_PATH_TOPIC, cv.STREAM_QOS)
        # the predicted path, allocated once (PathBuffer), for the grid times _pred_t
        self._pred_buf, self._pred_t, self._pred_offsets = None, None, None
        self.diag_pub = self.create_publisher(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, 10)
        best_effort = self.settings.state_reliability == "best_effort"
        if self.settings.state_input == "map":
            self.state_sub = self.create_subscription(Odometry, cv.MAP_ODOMETRY_TOPIC, self._on_map_odometry,
                                                      cv.SENSOR_QOS if best_effort else cv.STREAM_QOS)
        else:
            self.state_sub = self.create_subscription(Odometry, cv.STATE_TOPIC, self._on_state,
                                                      cv.STATE_SUB_QOS if best_effort else cv.STREAM_QOS)
        self.create_subscription(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, self._on_model, cv.LATCHED_QOS)
        self.create_timer(self.config.guidance.step_s, self._try_solve)
        # A /clock step wakes the deferred-solve check between ticks (the work runs in the executor).
        self._wake = self.create_guard_condition(self._try_solve)
        self._jump = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=Duration(nanoseconds=1), min_backward=Duration(nanoseconds=-1),
                          on_clock_change=True),
            post_callback=self._on_jump)
        self.create_timer(self.settings.diagnostics_period_s, self._report_waiting,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"guidance ready: N = {self.ocp.N}, dt = {self.ocp.dt} s, "
                               f"up to {self.ocp.nc} terrain coefficients")

    # --- parameters ----------------------------------------------------------------------------
    def _solve_ocp(self, x, terrain, clearance_m=None, floor=None, min_clearance_m=None):
        return self.ocp.solve(x, terrain, clearance_m=clearance_m, floor=floor, min_clearance_m=min_clearance_m,
                              plan=self.path_plan)

    def _make_plan(self) -> None:
        """The whole-path plan of the current terrain (core/guidance/plan.py), solved here in the executor:
        a path change costs one plan solve (typically 0.2-2 s); ticks missed meanwhile are counted."""
        self.path_plan = None
        if not self.config.guidance.plan_enabled or self.terrain is None:
            return
        if self.config.guidance.floor_enabled and self.floor is None:
            return
        t0 = time.perf_counter()
        try:
            plan = path_plan(self.config, self.terrain, self.floor, self.clearance_m)
        except Exception as exc:  # noqa: BLE001 - no plan: the guidance flies without the terminal cost
            self.get_logger().error(f"path plan failed ({type(exc).__name__}: {exc}); flying without it")
            return
        if not plan.success:
            self.get_logger().warning(f"path plan did not converge ({plan.status}); flying without it")
        else:
            self.get_logger().info(f"path plan: {plan.t[-1]:.1f} s over {plan.length_m:.0f} m "
                                   f"in {time.perf_counter() - t0:.2f} s")
        self.path_plan = plan

    def _floor_fn(self, p_x):
        """Required minimum altitude h_floor(p_x) + h_min of the current floor (for the safe command)."""
        return self.floor.at(p_x) + self.config.guidance.min_clearance_m

    def _build_ocp(self, guidance) -> GuidanceOCP:
        return GuidanceOCP(self.vehicle, guidance, self.config.aero, self.config.truth.pitch_offset_rad)

    def _on_set(self, config, changed: dict) -> str | None:
        for name in changed:
            if name in FOREIGN_DYNAMIC:
                return f"{name}: not set here: {FOREIGN_DYNAMIC[name]}"
        guidance = config.guidance
        self._set_generation += 1
        generation = self._set_generation

        def build():
            ocp = self._build_ocp(guidance)
            if generation == self._set_generation:  # a later set supersedes this one
                self._pending_ocp = (ocp, guidance)

        threading.Thread(target=build, name="guidance_rebuild", daemon=True).start()
        self.get_logger().info(f"parameters {changed}: building the solver; it takes over at a tick")
        return None

    def _swap_ocp(self) -> None:
        ocp, guidance = self._pending_ocp
        self._pending_ocp = None
        self.ocp = ocp
        old = self.config.guidance
        self.config = dataclasses.replace(self.config, guidance=guidance)
        if any(getattr(old, n) != getattr(guidance, n) for n in PLAN_INPUTS):
            self._make_plan()  # the plan keeps h_min + margin: a new h_min needs a new plan
        self.warm = False
        self.parameter_updates += 1
        self.get_logger().info(f"new guidance parameters in force (update {self.parameter_updates}), cold start")

    # --- inputs ---------------------------------------------------------------------------------
    def _on_state(self, msg: Odometry) -> None:
        self._accept_state(*cv.odometry_to_state(msg))

    def _on_map_odometry(self, msg: Odometry) -> None:
        """Map-frame odometry (node.state_input = map): projected onto the current path (core/mission/leg.py)."""
        try:
            r, v, stamp = cv.odometry_to_map_state(msg)
        except ValueError as exc:  # not a rotation
            self.bad_states += 1
            self.get_logger().error(f"rejected map-frame state ({exc}); rejected so far: {self.bad_states}",
                                    throttle_duration_sec=2.0)
            return
        self._map_raw = (r, v, stamp)
        if self.leg is not None:
            self._project_map_state(r, v, stamp)
        elif self.terrain is not None:
            self.bad_states += 1
            self.get_logger().error("rejected map-frame state: the terrain model carries no map-frame path "
                                    f"(node.state_input = map needs one); rejected so far: {self.bad_states}",
                                    throttle_duration_sec=2.0)

    def _project_map_state(self, r, v, stamp, held: bool = False) -> None:
        try:
            ls = self.leg.project(r, v)
        except ValueError as exc:  # non-finite position or velocity
            self.bad_states += 1
            self.get_logger().error(f"rejected map-frame state ({exc}); rejected so far: {self.bad_states}",
                                    throttle_duration_sec=2.0)
            return
        if abs(ls.cross_track_m) > self.settings.max_cross_track_m:
            if held:  # the last measurement is not on the new path (the end of the previous leg): drop it,
                # and the dead-reckoning base with it: until a state on the new path arrives the guidance
                # waits (WARN, no command) instead of predicting along a path the vehicle has left
                self.state, self.state_ns = None, -(1 << 62)
                self._est = self._plan = None
                return
            self.off_path_states += 1
            self.get_logger().warning(
                f"rejected map-frame state: {ls.cross_track_m:.1f} m across the path (node.max_cross_track_m = "
                f"{self.settings.max_cross_track_m} m); rejected so far: {self.off_path_states}",
                throttle_duration_sec=2.0)
            return
        self.leg_state = ls
        if held:  # the same measurement on a new path: not a new stamp
            self.state = ls.x
            return
        self._accept_state(ls.x, stamp)

    def _accept_state(self, x, stamp: int) -> None:
        why = state_problem(x)
        if why is not None:
            self.bad_states += 1
            self.get_logger().error(f"rejected state ({why}); rejected so far: {self.bad_states}",
                                    throttle_duration_sec=2.0)
            return
        now = self.get_clock().now().nanoseconds
        held_stale = now - self.state_ns > cv.s_to_ns(self.settings.max_state_age_s)
        if stamp > now + cv.s_to_ns(self.settings.max_future_s) + cv.STAMP_TOL_NS:
            why = f"stamp {stamp * 1e-9:.3f} s is ahead of the clock ({now * 1e-9:.3f} s)"
        elif stamp <= self.state_ns and not held_stale:
            why = (f"stamp {stamp * 1e-9:.3f} s is a duplicate" if stamp == self.state_ns else
                   f"stamp {stamp * 1e-9:.3f} s is older than the newest ({self.state_ns * 1e-9:.3f} s)")
        if why is not None:
            if stamp < self.state_ns:
                self._older = (x, stamp)  # after a backward clock jump this is the first new state
            self.rejected_stamps += 1
            self.get_logger().warning(f"rejected state: {why}; rejected so far: {self.rejected_stamps}",
                                      throttle_duration_sec=2.0)
            return
        self.state, self.state_ns = x, stamp
        self._try_solve()

    def _on_model(self, msg: Float64MultiArray) -> None:
        try:
            L, h_c, c = cv.decode_terrain_model(msg)
            model = TerrainModel(length_m=L, coefficients=c)
            floor = cv.decode_terrain_floor(msg)
            leg = cv.decode_terrain_leg(msg)
            if c.size > self.ocp.nc:
                raise ValueError(f"{c.size} coefficients > {self.ocp.nc} (guidance.max_terrain_order)")
        except ValueError as exc:
            self.get_logger().error(f"ignoring invalid terrain model: {exc}")
            return
        changed = (self.terrain is None or L != self.terrain.length_m or h_c != self.clearance_m
                   or c.shape != self.terrain.coefficients.shape
                   or not np.array_equal(c, self.terrain.coefficients)
                   or (floor is None) != (self.floor is None)
                   or (floor is not None and not np.array_equal(floor.values, self.floor.values)))
        if changed and self.settings.reset_on_new_terrain:
            self.ocp.reset()
            self.warm = False
            self._plan = None  # a plan over the old terrain must not outlive it
        self.terrain, self.clearance_m, self.floor = model, h_c, floor
        self._new_path = self._new_path or changed
        if leg is not None and (self.leg is None or not np.array_equal(leg.P, self.leg.P) or leg.kappa != self.leg.kappa):
            self.leg = leg
            if self._map_raw is not None and self.settings.state_input == "map":
                r, v, stamp = self._map_raw  # the newest measurement, measured against the new path
                self._project_map_state(r, v, stamp, held=stamp == self.state_ns)
        elif leg is None:
            self.leg = None
        self.floor_fn = self._floor_fn if floor is not None else None
        if changed or self.path_plan is None:
            self._make_plan()
        self.get_logger().info(f"terrain model: L = {L:.1f} m, h_c = {h_c} m, n = {c.size - 1}, "
                               + (f"floor of {floor.values.size} samples" if floor is not None else "no floor"))
        if h_c != self.config.guidance.clearance_m:
            self.get_logger().warning(
                f"guidance.clearance_m = {self.config.guidance.clearance_m} on this node is not used: h_c = {h_c} m "
                "comes from the terrain model (terrain_server's guidance.clearance_m)", once=True)
        self._try_solve()

    def _on_jump(self, jump) -> None:
        change = getattr(jump, "clock_change", None)
        if change is None and isinstance(jump, dict):
            change = jump.get("clock_change")
        delta = getattr(jump, "delta", None)
        if delta is None and isinstance(jump, dict):
            delta = jump.get("delta")
        delta_ns = getattr(delta, "nanoseconds", delta) or 0
        if change in (ClockChange.ROS_TIME_ACTIVATED, ClockChange.ROS_TIME_DEACTIVATED):
            self._clock_event = f"clock source changed ({ClockChange(change).name})"
        elif delta_ns < 0:
            self._clock_event = f"clock jumped back by {-delta_ns * 1e-9:.3f} s"
        self._wake.trigger()

    def _reset_time(self, why: str) -> None:
        """After a backward clock jump or a clock-source switch: forget ticks, state and warm start."""
        self.clock_resets += 1
        self.last_tick = -1
        self.state, self.state_ns = None, -(1 << 62)
        self._plan = self._est = None
        self.ocp.reset()
        self.warm = False
        now = self.get_clock().now().nanoseconds
        if self._older is not None:  # the restarted source's first state may precede the clock jump
            x, stamp = self._older
            if now - cv.s_to_ns(self.settings.max_state_age_s) <= stamp <= now + cv.s_to_ns(self.settings.max_future_s):
                self.state, self.state_ns = x, stamp
        self._older = None
        self.get_logger().warning(f"{why}: tick state and warm start reset (resets: {self.clock_resets})")
        self._diag(cv.WARN, f"{why}; reset", {"clock_resets": self.clock_resets})

    # --- tick logic -----------------------------------------------------------------------------
    def missing(self) -> list[str]:
        out = []
        if self.state is None and self._est is None:
            out.append(f"state ({self.state_sub.topic_name})")
        if self.terrain is None:
            out.append(f"terrain model ({cv.TERRAIN_MODEL_TOPIC})")
        elif self.config.guidance.floor_enabled and self.floor is None:
            out.append(f"clearance floor (the {cv.TERRAIN_MODEL_TOPIC} message has none; guidance.floor_enabled)")
        return out

    def _try_solve(self) -> None:
        now = self.get_clock().now().nanoseconds
        if self._clock_event is not None:
            why, self._clock_event = self._clock_event, None
            self._reset_time(why)
        elif self.last_tick >= 0 and now < (self.last_tick - 1) * self.dt_ns:
            self._reset_time(f"clock is {(self.last_tick * self.dt_ns - now) * 1e-9:.3f} s behind the last tick")
        if self.missing():
            return
        k = (now + cv.STAMP_TOL_NS) // self.dt_ns
        if k <= self.last_tick:
            return
        tick_ns = k * self.dt_ns
        if self.state is not None and self.state_ns >= tick_ns - cv.STAMP_TOL_NS:
            stale = False
        elif now >= tick_ns + self.dt_ns // 2:
            stale = True
        else:
            return  # defer: the state of t_k is on its way
        if self.last_tick >= 0 and k > self.last_tick + 1 and not self._new_path:
            self.missed_ticks += k - self.last_tick - 1  # (the time between two paths, a turn, is not)
        self.last_tick = k
        self._new_path = False
        age_s = (now - self.state_ns) * 1e-9 if self.state is not None else math.inf
        if age_s > self.settings.max_state_age_s:
            self.stale_ticks += 1
            self._fly_safe(tick_ns, f"no fresh state (latest {age_s:.2f} s old > node.max_state_age_s = "
                                    f"{self.settings.max_state_age_s} s)", {"state_age_s": age_s})
            return
        self.stale_solves += stale
        self._solve(age_s, stale)

    def _solve(self, age_s: float, stale: bool) -> None:
        if self._pending_ocp is not None:
            self._swap_ocp()
        warm = self.warm
        stamp = self.state_ns
        self._est = (self.state.copy(), stamp, None)
        try:
            sol = self.solve_fn(self.state, self.terrain, clearance_m=self.clearance_m, floor=self.floor,
                                min_clearance_m=self.config.guidance.min_clearance_m)
            why = usable_solution(sol, self.vehicle)
        except Exception as exc:  # noqa: BLE001 - any solver exception is a failed solve
            sol, why = None, f"solver raised {type(exc).__name__}: {exc}"
        self.solves += 1
        if sol is not None:
            self.deadline_misses += sol.solve_time_s > self.ocp.dt
        values = {"stamp_ns": stamp, "state_age_s": age_s, "start": "warm" if warm else "cold",
                  "solves": self.solves}
        if self.leg_state is not None:
            values.update(cross_track_m=self.leg_state.cross_track_m, cross_speed_mps=self.leg_state.cross_speed_mps)
        if sol is not None:
            values.update(solve_time_ms=sol.solve_time_s * 1e3, status=sol.status, iterations=sol.iterations,
                          cost=sol.cost, floor_slack_max_m=sol.floor_slack_max_m,
                          speed_slack_max_mps=sol.speed_slack_max_mps)
        plan, plan_ns = self._plan if self._plan is not None else (None, stamp)
        u, mode = choose_command(sol, why, plan, (stamp - plan_ns) * 1e-9, self.state, self.vehicle,
                                 self.ocp.dt, self.floor_fn)
        if mode == "nmpc":
            self.warm = True
            self.last_solution = sol
            self._plan = (sol, stamp)
            self._publish(u, stamp, "nmpc")
            if self._pred_buf is None or not np.array_equal(self._pred_t, sol.t):
                self._pred_buf, self._pred_t = cv.PathBuffer(len(sol.t)), sol.t.copy()
                self._pred_offsets = np.rint(sol.t * 1e9).astype(np.int64)  # times of X on the grid
            self.pred_pub.publish(self._pred_buf.fill(sol.X[:, 0], sol.X[:, 1], stamp + self._pred_offsets))
            level = cv.OK if not stale else cv.WARN
            message = sol.status if not stale else f"{sol.status} (stale state, {age_s:.3f} s old)"
            self._diag(level, message, self._counters(values))
            return
        # Failed: never flown. Cold start next time; fly the last good plan, then the safe command.
        self.failures += 1
        self.ocp.reset()
        self.warm = False
        self.get_logger().error(f"solve failed ({why}); not flown (failures: {self.failures})",
                                throttle_duration_sec=2.0)
        if mode == "plan":
            self.plan_commands += 1
            self._publish(u, stamp, "plan")
            self._diag(cv.WARN, f"solve failed ({why}); flying the previous plan "
                                f"({(stamp - plan_ns) * 1e-9:.2f} s old)", self._counters(values))
            return
        self._plan = None
        self._fly_safe(stamp, f"solve failed ({why}); no plan left", values, x=self.state)

    def _fly_safe(self, stamp: int, why: str, values: dict, x: np.ndarray | None = None) -> None:
        """Publish the safe command. Without a fresh x, the last state is predicted forward."""
        if x is None:
            x0, t0, u_held = self._est if self._est is not None else (self.state, self.state_ns, None)
            u_held = u_held if u_held is not None else (self.commands[-1][1] if self.commands else np.zeros(2))
            x = predict_state(x0, u_held, max(stamp - t0, 0) * 1e-9, self.vehicle, self.ocp.dt)
            if state_problem(x) is not None:  # prediction left the model's domain: restart from the data
                x = x0
        cmd = safe_command(x, self.vehicle, self.floor_fn)
        self._est = (x, stamp, cmd.u)
        self.safe_commands += 1
        self._publish(cmd.u, stamp, "safe")
        self.get_logger().error(f"{why}: safe command (hold V_bar, climb to {cmd.gamma_target_rad:.3f} rad)",
                                throttle_duration_sec=2.0)
        values = dict(values, stamp_ns=stamp, status="safe_command", gamma_target_rad=cmd.gamma_target_rad)
        self._diag(cv.ERROR, f"SAFE COMMAND: {why}", self._counters(values))

    def _publish(self, u: np.ndarray, stamp: int, mode: str) -> None:
        # Last line of defence: nothing non-finite or out of bounds leaves the node.
        if not np.all(np.isfinite(u)):  # pragma: no cover - fallback commands are finite by construction
            raise RuntimeError(f"refusing to publish a non-finite command {u.tolist()}")
        if self.ocp.limits is not None and self.state is not None:  # exact thrust limits at the state
            u = np.asarray(self.ocp.limits.project(self.state, u), dtype=float)
        else:
            u = clip_to_bounds(u, self.vehicle)
        self.mode = mode
        self.commands_published += 1
        self.commands.append((stamp, u.copy()))
        self.command_modes.append((stamp, mode))
        self.cmd_pub.publish(cv.vector_to_wrench(u, stamp, cv.VELOCITY_FRAME))
        thrust = (np.asarray(self.ocp.limits.thrusts(self.state, u), dtype=float).reshape(-1)
                  if self.ocp.limits is not None and self.state is not None else thrusts(u, self.vehicle))
        self.thrust_pub.publish(cv.vector_to_wrench(thrust, stamp))

    def _counters(self, values: dict) -> dict:
        return dict(values, mode=self.mode, deadline_misses=self.deadline_misses,
                    stale_solves=self.stale_solves, missed_ticks=self.missed_ticks,
                    solver_failures=self.failures, plan_commands=self.plan_commands,
                    safe_commands=self.safe_commands, stale_ticks=self.stale_ticks,
                    bad_states=self.bad_states, rejected_stamps=self.rejected_stamps,
                    clock_resets=self.clock_resets, off_path_states=self.off_path_states)

    def _report_waiting(self) -> None:
        missing = self.missing()
        if not missing:
            return
        why = "waiting for " + " and ".join(missing) + "; publishing no command"
        self.get_logger().warning(why, throttle_duration_sec=5.0)
        self._diag(cv.WARN, why, {"solves": self.solves})

    def _diag(self, level, message: str, values: dict) -> None:
        self.diag_pub.publish(cv.diagnostic(DIAG_NAME, level, message, values,
                                            self.get_clock().now().nanoseconds))


def main(argv=None) -> int:
    return run_node(lambda: Guidance(), NAME, argv)


if __name__ == "__main__":
    raise SystemExit(main())
