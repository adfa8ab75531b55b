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
  /tfnmpc/attitude_reference  QuaternionStamped  the pitch to hold, theta_hold + dtheta (convert.py), sent
                          just before the command it goes with (the envelope model's dtheta; else theta_hold)
  /tfnmpc/predicted_path  Path           N+1 predicted states (x = p_x, z = h), good solves only
  /diagnostics            tfnmpc/guidance: mode (nmpc / escape / plan / shifted / safe; escape is an ERROR:
                          the pitch left its band to keep h_min, core/guidance/escape.py), pitch_offset_rad,
                          pitch_band_rad, solve time, status, counters, and
                          where the vehicle is against the profile at the state solved from: p_x_m,
                          h_m, V_T_mps, h_r_m (the reference), clearance_m = h - h_t(p_x) (above the terrain
                          model), floor_clearance_m = h - h_floor(p_x) (above the clearance floor of
                          the true DEM, when there is one; to be kept >= h_min); command_adjusted is
                          True (a WARN, with adjusted_n in N) when a good solve's u0 had to be moved onto
                          the OCP's input constraints before it was flown
Lockstep determinism: if the latest state is older than t_k the solve is deferred until a state
stamped >= t_k arrives; once the clock passes t_k + dt/2 it solves with the latest state and counts
it as stale. So in accelerated mode every command comes from the state at exactly t_k, as in the
core closed loop. Until a state and a terrain model are present nothing is published except a
throttled warning and a WARN diagnostic naming what is missing. The tick timer is re-armed after
every call for the next instant the tick loop can decide something (core/guidance/tick.py
`next_wake`: the next tick, the end of the wait for a state, the instant the held state grows older
than node.max_state_age_s), so the decisions depend on the clock alone, never on the phase of a timer.

Bounded ticks (node.enforce_budget; by default on the wall clock, not on sim time, where the lockstep
sim waits for each command and a run stays reproducible): each solve stops at guidance.tick_budget_s
(a cut solve flies the previous solution shifted in time, mode "shifted", WARN; then the safe
command); a cold start (after a failure or a new parameter set) that does not fit the budget goes
on in a worker thread while the ticks fly as after a cut, a new terrain model starts one at once from
the path's nominal entry (the first state then finds the solver warm), and so does the path plan when
it comes into force (from the held state); and the path plan of a new path is solved in a
worker process: until it is ready the guidance flies without it (the terminal cost off;
`plan_in_force` in the diagnostics).

Faults (docs/faults.md): a failed or non-finite solve is never published; the node flies the last
good plan while it lasts, then the safe command, and cold starts the next solve (the fallback state
machine, core/guidance/fallback.py). No state for node.max_state_age_s: the safe command from the last
state predicted forward with the commands sent since, ERROR diagnostic. Bad states and out-of-order,
duplicate or future stamps are rejected and counted. A backward clock jump or a use_sim_time switch
resets the tick state and the warm start. Solves go through `self.solve_fn` (tests replace it).

What is decided without ROS lives in the core, shared with the replay check (bag/replay_check.py):
core/guidance/tick.py (held state, stamp filtering, tick schedule, dead reckoning, counters, the
fallback) and core/guidance/session.py (OCP, path plan, terrain model in force, in-flight parameter
sets). This node declares the parameters, converts messages, runs the timers and publishes. Each tick's
diagnostic carries `parameter_set`, the number of the in-flight parameter set in force (0: the start-up
parameters; the n-th accepted set is the n-th /parameter_events entry of this node that changes one of
its own parameters), so a replay applies a recorded set at the tick it took over.
"""

from __future__ import annotations

import gc
import math
import threading
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, WrenchStamped
from nav_msgs.msg import Odometry, Path
from rclpy.clock import Clock, ClockType, JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from ..core.guidance.fallback import ESCAPE, NMPC, PLAN, SAFE, SHIFTED, TRACK, Solved
from ..core.guidance.session import GuidanceSession
from ..core.guidance.tick import COUNTER_NAMES, TickLoop
from ..core.guidance.transcription import reference_altitude
from ..core.mission.metrics import held_pitch
from ..core.terrain.profile import TerrainModel
from ..core.vehicle.exact_limits import commanded_thrusts
from . import convert as cv
from . import diag_keys as dk
from .common import add_dynamic_callback, declare_node_parameters, load_node_config, overrides, run_node
from .guidance_settings import GuidanceNodeSettings
from .guidance_status import clock_event, solve_values
from .range_fusion import RangeFusion

__all__ = ["Guidance", "GuidanceNodeSettings", "DYNAMIC", "FOREIGN_DYNAMIC", "solve_values", "clock_event", "main"]

NAME = "guidance"
G = dk.Guidance
DIAG_NAME = dk.GUIDANCE
MIN_SOLVE_FRACTION = 0.25  # a bounded tick with less than this share of the budget left does not solve
# Applied in flight (a new solver is built in the background and swapped in at a tick).
DYNAMIC = frozenset(f"guidance.{n}" for n in (
    "weight_speed", "weight_altitude", "weight_u1", "weight_u2", "min_clearance_m",
    "floor_weight_l1", "floor_weight_l2", "speed_weight_l1", "speed_weight_l2", "plan_weight_downrange",
    "plan_weight_altitude", "plan_weight_flight_path", "plan_weight_speed", "plan_scale_downrange_m",
    "plan_scale_altitude_m", "plan_scale_speed_mps", "plan_scale_flight_path_rad"))
# Known but changed elsewhere: h_c is terrain_server's parameter and comes with the terrain model.
FOREIGN_DYNAMIC = {"guidance.clearance_m": "h_c is set on terrain_server (its guidance.clearance_m) and "
                                           "reaches the guidance in /tfnmpc/terrain_model"}


class Guidance(Node):
    def __init__(self, *, context=None, parameters: dict | None = None, name: str = NAME, cli_args=None):
        super().__init__(name, context=context, parameter_overrides=overrides(parameters), cli_args=cli_args)
        declare_node_parameters(self, GuidanceNodeSettings, DYNAMIC | set(FOREIGN_DYNAMIC))
        config, self.settings = load_node_config(self, GuidanceNodeSettings)
        self.vehicle = config.vehicle
        logger = self.get_logger()
        self.session = GuidanceSession(config, log=lambda level, text: getattr(logger, level)(text))
        self.loop = TickLoop(config.vehicle, config.guidance.step_s, self.settings.max_state_age_s,
                             self.settings.max_future_s)
        # (GuidanceOCP, GuidanceParams, set number) built by a set, swapped in at a tick
        self._pending_ocp = None
        self._set_generation = self.parameter_set = 0  # in-flight sets accepted; the one in force
        self.solve_fn = self.session.solve_ocp  # test hook: failure injection replaces this callable
        add_dynamic_callback(self, GuidanceNodeSettings, self._on_set)
        self.leg = None              # core.leg.Leg: the path in the map frame (map input)
        self._map_raw = None         # (r, v, stamp) of the newest map-frame state, for a re-projection
        self.leg_state = None        # core.leg.LegState of the state in use (map input)
        self.commands_published = 0
        self.last_solution = None
        self._clock_event: str | None = None
        self.mode = NMPC
        n = self.settings.history_length
        self.commands: deque[tuple[int, np.ndarray]] = deque(maxlen=n)  # (stamp_ns, u), in-process use
        self.command_modes: deque[tuple[int, str]] = deque(maxlen=n)

        self.cmd_pub = self.create_publisher(WrenchStamped, cv.COMMAND_TOPIC, cv.STREAM_QOS)
        self.thrust_pub = self.create_publisher(WrenchStamped, cv.THRUST_TOPIC, cv.STREAM_QOS)
        self.att_pub = self.create_publisher(QuaternionStamped, cv.ATTITUDE_REFERENCE_TOPIC, cv.STREAM_QOS)
        self.theta_hold = held_pitch(self.config)  # the attitude the mission holds (trim + offset)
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
        # the terrain estimator (estimator.enabled): /tfnmpc/range fused at each solve (nodes/range_fusion.py)
        self.fusion = RangeFusion(self, config) if config.estimator.enabled else None
        # Re-armed after every call for the next decision (tick loop next_wake); the first at one period.
        self.tick_timer = self.create_timer(config.guidance.step_s, self._try_solve)
        # A /clock step wakes the deferred-solve check between ticks (the work runs in the executor).
        self._wake = self.create_guard_condition(self._try_solve)
        self._jump = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=Duration(nanoseconds=1), min_backward=Duration(nanoseconds=-1),
                          on_clock_change=True),
            post_callback=self._on_jump)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._waiting_since_ns = None  # steady time the current wait was first seen (_report_waiting)
        self.wait_warnings = 0          # waits logged as WARN (longer than node.wait_warn_after_s)
        self.create_timer(self.settings.diagnostics_period_s, self._report_waiting, clock=self._steady)
        # A full collection scans every object the collector tracks, and holds every thread of the
        # process meanwhile (0.1-0.2 s, one or two ticks, in a process holding many nodes' worth of
        # objects). What exists after setup (the solvers, the terrain, rclpy's entities) lives as long
        # as the node: frozen out of the collector, collections scan only what the ticks allocate.
        gc.freeze()
        self.get_logger().info(f"guidance ready: N = {self.ocp.N}, dt = {self.ocp.dt} s, "
                               f"up to {self.ocp.nc} terrain coefficients")

    def _now(self) -> int:
        return self.get_clock().now().nanoseconds

    def destroy_node(self):
        self.session.close()  # a background path plan stops and its thread ends
        return super().destroy_node()

    def bounded(self) -> bool:
        """Whether ticks are bounded now (node.enforce_budget; auto: on the wall clock)."""
        mode = self.settings.enforce_budget
        return mode == "always" or (mode == "auto" and not self.get_clock().ros_time_is_active)

    def _arm(self) -> None:
        """The tick timer fires next at the tick loop's next decision (never later than one period)."""
        now = self._now()
        wait = min(max(self.loop.next_wake(now) - now, 100_000), self.loop.dt_ns)
        self.tick_timer.timer_period_ns = wait
        self.tick_timer.reset()

    # --- parameters ----------------------------------------------------------------------------
    def _on_set(self, config, changed: dict) -> str | None:
        for name in changed:
            if name in FOREIGN_DYNAMIC:
                return f"{name}: not set here: {FOREIGN_DYNAMIC[name]}"
        guidance = config.guidance
        self._set_generation += 1
        generation = self._set_generation

        def build():
            ocp = self.session.build(guidance)
            if generation == self._set_generation:  # a later set supersedes this one
                self._pending_ocp = (ocp, guidance, generation)

        threading.Thread(target=build, name="guidance_rebuild", daemon=True).start()
        self.get_logger().info(f"parameters {changed}: building the solver; it takes over at a tick")
        return None

    def _swap_ocp(self) -> None:
        ocp, guidance, self.parameter_set = self._pending_ocp
        self._pending_ocp = None
        self.session.background_plan = self.bounded()
        self.session.take_over(ocp, guidance)
        self.get_logger().info(f"new guidance parameters in force (update {self.parameter_updates}), cold start")

    # --- inputs ---------------------------------------------------------------------------------
    def _on_state(self, msg: Odometry) -> None:
        self._accept_state(*cv.odometry_to_state(msg))

    def _on_map_odometry(self, msg: Odometry) -> None:
        """Map-frame odometry (node.state_input = map): projected onto the current path (core/mission/leg.py)."""
        try:
            r, v, stamp = cv.odometry_to_map_state(msg)
        except ValueError as exc:  # not a rotation
            self._bad_map_state(str(exc))
            return
        self._map_raw = (r, v, stamp)
        if self.leg is not None:
            self._project_map_state(r, v, stamp)
        elif self.terrain is not None:
            self._bad_map_state("the terrain model carries no map-frame path (node.state_input = map needs one)")

    def _bad_map_state(self, why: str) -> None:
        self.loop.counters.bad_states += 1
        self.get_logger().error(f"rejected map-frame state ({why}); rejected so far: {self.bad_states}",
                                throttle_duration_sec=2.0)

    def _project_map_state(self, r, v, stamp, held: bool = False) -> None:
        try:
            ls = self.leg.project(r, v)
        except ValueError as exc:  # non-finite position or velocity
            self._bad_map_state(str(exc))
            return
        if abs(ls.cross_track_m) > self.settings.max_cross_track_m:
            if held:  # the last measurement is not on the new path (the end of the previous leg): drop it,
                # and the dead-reckoning base with it: until a state on the new path arrives the guidance
                # waits (WARN, no command) instead of predicting along a path the vehicle has left
                self.loop.drop_state()
                return
            self.loop.counters.off_path_states += 1
            self.get_logger().warning(
                f"rejected map-frame state: {ls.cross_track_m:.1f} m across the path (node.max_cross_track_m = "
                f"{self.settings.max_cross_track_m} m); rejected so far: {self.off_path_states}",
                throttle_duration_sec=2.0)
            return
        self.leg_state = ls
        if held:  # the same measurement on a new path: not a new stamp
            self.loop.state = ls.x
            return
        self._accept_state(ls.x, stamp)

    def _accept_state(self, x, stamp: int) -> None:
        rejected = self.loop.offer(x, stamp, self._now())
        if rejected is None:
            if self.fusion is not None:
                self.fusion.on_state(stamp, x)  # where the vehicle was when a range was read
            self._try_solve()
        elif rejected.kind == "state":
            self.get_logger().error(f"rejected state ({rejected.why}); rejected so far: {self.bad_states}",
                                    throttle_duration_sec=2.0)
        elif stamp == self.loop.state_ns and np.array_equal(x, self.loop.state):
            # the accelerated sim sends a tick's state again while it waits for the command: expected
            self.get_logger().debug(f"state sent again: {rejected.why}")
        else:
            self.get_logger().warning(f"rejected state: {rejected.why}; rejected so far: {self.rejected_stamps}",
                                      throttle_duration_sec=2.0)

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
        reset = self.settings.reset_on_new_terrain
        self.session.background_plan = self.bounded()
        changed = self.session.set_terrain(model, h_c, floor, reset)
        if self.fusion is not None:
            self.fusion.on_model(msg, model, floor, changed)
        if changed and reset:
            self.loop.fallback.forget()  # a plan over the old terrain must not outlive it
        self.loop.new_path = self.loop.new_path or changed
        self._prime()
        if leg is not None and (self.leg is None or leg.kappa != self.leg.kappa
                                or not np.array_equal(leg.P, self.leg.P)):
            self.leg = leg
            if self._map_raw is not None and self.settings.state_input == "map":
                r, v, stamp = self._map_raw  # the newest measurement, measured against the new path
                self._project_map_state(r, v, stamp, held=stamp == self.loop.state_ns)
        elif leg is None:
            self.leg = None
        self.get_logger().info(f"terrain model: L = {L:.1f} m, h_c = {h_c} m, n = {c.size - 1}, "
                               + (f"floor of {floor.values.size} samples" if floor is not None else "no floor"))
        if h_c != self.config.guidance.clearance_m:
            self.get_logger().warning(
                f"guidance.clearance_m = {self.config.guidance.clearance_m} on this node is not used: h_c = {h_c} m "
                "comes from the terrain model (terrain_server's guidance.clearance_m)", once=True)
        self._try_solve()

    def _on_jump(self, jump) -> None:
        self._clock_event = clock_event(jump) or self._clock_event
        self._wake.trigger()

    def _reset_time(self, why: str) -> None:
        """After a backward clock jump or a clock-source switch: forget ticks, state and warm start."""
        self.loop.reset_time(self._now())
        self.session.reset()
        self.get_logger().warning(f"{why}: tick state and warm start reset (resets: {self.clock_resets})")
        self._diag(cv.WARN, f"{why}; reset", {G.CLOCK_RESETS: self.clock_resets})

    # --- tick logic -----------------------------------------------------------------------------
    def missing(self) -> list[str]:
        out = [] if self.loop.has_state else [f"state ({self.state_sub.topic_name})"]
        lacking = self.session.missing()
        if lacking == ["terrain model"]:
            out.append(f"terrain model ({cv.TERRAIN_MODEL_TOPIC})")
        elif lacking:
            out.append(f"clearance floor (the {cv.TERRAIN_MODEL_TOPIC} message has none; guidance.floor_enabled)")
        return out

    def _try_solve(self) -> None:
        try:
            self._decide()
        finally:
            self._arm()

    def _decide(self) -> None:
        now = self._now()
        if self._clock_event is not None:
            why, self._clock_event = self._clock_event, None
            self._reset_time(why)
        elif (behind := self.loop.clock_behind(now)) is not None:
            self._reset_time(behind)
        if self.missing():
            return
        if self.fusion is not None and self.loop.state is not None and self.fusion.waiting(
                self.loop.state_ns, self.get_clock().ros_time_is_active):
            return  # lockstep: the range reading of this state's instant is on its way (nodes/range_fusion.py)
        tick = self.loop.due(now)
        if tick is None:
            return
        if tick.fresh:
            self._solve(tick)
            return
        why = (f"no fresh state (latest {tick.state_age_s:.2f} s old > node.max_state_age_s = "
               f"{self.settings.max_state_age_s} s)")
        d = self.loop.fly_without_state(tick.t_ns, why, self.floor_fn, self.session.inputs)
        self._publish(d, tick.t_ns)
        self._report_safe(d, tick.t_ns, why, {G.STATE_AGE_S: tick.state_age_s})

    def _solve(self, tick) -> None:
        if self._pending_ocp is not None:
            self._swap_ocp()
        s, loop = self.session, self.loop
        loop.fallback.path_plan = s.path_plan if s.plan_in_force else None  # TRACK's plan
        budget = self._budget_s(tick)
        if s.poll() and budget is not None and s.warm:
            # A path plan finished in the background comes into force: the terminal cost switches on, and
            # the optimum moves further than a tick's budget of SQP iterations from the warm start reaches
            # (measured: a run of cuts). A cold start with the plan, in the background, while the ticks fly
            # the last solution shifted in time.
            s.reset()
            s.cold_start(loop.state, self.solve_fn)
        warm, stamp = s.warm, loop.state_ns
        if budget is not None and s.cold_start_pending and (cold := s.cold_start()) != "ready":
            self._fly_without_solve(f"cold start solving in the background ({cold})", "cold_start_" + cold,
                                    stamp, tick)
            return
        if budget is not None and budget < MIN_SOLVE_FRACTION * self.config.guidance.tick_budget_s:
            self._fly_without_solve(f"no time left for a solve in this tick ({budget * 1e3:.0f} ms)", "no_time",
                                    stamp, tick)
            return
        if self.fusion is not None:  # the estimated ground of this solve: never a new terrain model
            s.ground = self.fusion.ground_for(stamp, loop.state)
        result = loop.solve(lambda x: s.solve(x, self.solve_fn, budget_s=budget), s.inputs)
        d = loop.fly_solved(result, s.floor_fn, s.inputs, escape=s.escape.leaves_band(result.sol))
        if self.fusion is not None:
            self.fusion.after(d)
        change = s.after(d, result.sol, stamp * 1e-9)
        if change is not None and change.entered:  # rclpy: one severity per call site
            self.get_logger().error("ESCAPE: " + change.why)
        elif change is not None:
            self.get_logger().info("back to the pitch band: " + change.why)
        if d.budget_cut and not warm:  # a cold start that does not fit the budget goes on in the background
            s.reset()
            s.cold_start(loop.state, self.solve_fn)
        values = solve_values(result.sol, stamp, tick.state_age_s, warm, self.solves, self.leg_state)
        values.update(self._profile_values())
        if budget is not None:
            values[G.TICK_BUDGET_MS] = budget * 1e3
        self._publish(d, stamp)
        values[G.COMMAND_ADJUSTED] = d.mode in (NMPC, ESCAPE) and d.adjusted
        values.update({G.PITCH_OFFSET_RAD: d.pitch_offset_rad, G.PITCH_BAND_RAD: s.escape.band_rad})
        if d.mode in (NMPC, ESCAPE):
            sol = self.last_solution = result.sol
            self._publish_prediction(sol, stamp)
            message = sol.status if not tick.stale else f"{sol.status} (stale state, {tick.state_age_s:.3f} s old)"
            level = cv.OK if not tick.stale else cv.WARN
            if d.mode == ESCAPE:  # the attitude is traded for safety: the sensor no longer faces the ground
                message = (f"ESCAPE: pitch offset {math.degrees(d.pitch_offset_rad):.1f} deg (band widened to "
                           f"{math.degrees(s.escape.band_rad):.0f} deg to keep h_min); {message}")
                level = cv.ERROR
            if d.adjusted:  # flying anything but the solve's own u0 is never silent
                values[G.ADJUSTED_N] = d.adjusted_n
                message += (f"; u0 moved {d.adjusted_n:.3g} N onto the input constraints "
                            f"({s.inputs.kind}) before it was flown")
                level = max(level, cv.WARN)
            self._diag(level, message, self._counters(values))
            return
        if d.budget_cut:
            # Not a failure: the solve ran out of time; its iterate is the next solve's warm start.
            cut = f"solve cut off at the tick budget ({budget * 1e3:.0f} ms left, {result.sol.iterations} iterations)"
            self.get_logger().warning(f"{cut}; budget cuts: {self.budget_cuts}", throttle_duration_sec=2.0)
            self._report_fallback(d, stamp, cut, values, "no previous solution left")
            return
        # Failed: never flown (the fallback flies the last good plan, then the safe command; cold start next).
        self.get_logger().error(f"solve failed ({d.reason}); not flown (failures: {self.failures})",
                                throttle_duration_sec=2.0)
        self._report_fallback(d, stamp, f"solve failed ({d.reason})", values, "no plan left")

    def _report_fallback(self, d, stamp: int, why: str, values: dict, none_left: str) -> None:
        """The diagnostic of a tick flown by the fallback (core/guidance/fallback.py): the previous solution
        or plan (WARN), the path plan tracked (WARN), or the safe command (ERROR, `none_left` says why)."""
        if d.mode in (SHIFTED, PLAN):
            what = "the previous solution shifted in time" if d.mode == SHIFTED else "the previous plan"
            self._diag(cv.WARN, f"{why}; flying {what} ({d.plan_age_s:.2f} s old)", self._counters(values))
        elif d.mode == TRACK:
            self._diag(cv.WARN, f"{why}; flying the path plan with feedback (it keeps the larger predicted "
                                "floor margin)", self._counters(values))
        else:
            self._report_safe(d, stamp, f"{why}; {none_left}", values)

    def _prime(self) -> None:
        """Bounded ticks, cold OCP, a new terrain model: the cold start from the path's nominal entry
        [0, h_t(0) + h_c, V_bar, 0] in the background, before the first state needs it. Its solution is
        never flown; it is the warm start of the first tick's solve (the vehicle enters the path near
        there), and the one-off set-up of the first IPOPT call is paid here, not at a tick."""
        s = self.session
        if not self.bounded() or s.warm or s.cold_start_pending or s.missing():
            return
        x = np.array([0.0, float(s.terrain.h_t(0.0)) + s.clearance_m, self.vehicle.nominal_speed_mps, 0.0])
        s.cold_start(x, self.solve_fn)

    def _fly_without_solve(self, why: str, status: str, stamp: int, tick) -> None:
        """A bounded tick without a solve (the cold start solves in the background, or no time is left):
        like a budget cut, the previous solution shifted in time while it lasts, else the safe command."""
        self.loop.fallback.path_plan = self.session.path_plan if self.session.plan_in_force else None
        d = self.loop.fly_solved(Solved(None, why, budget_cut=True), self.floor_fn, self.session.inputs)
        values = solve_values(None, stamp, tick.state_age_s, self.session.warm, self.solves, self.leg_state)
        values[G.STATUS] = status
        self._publish(d, stamp)
        if d.mode == SAFE:
            self._report_safe(d, stamp, why, values)
        else:
            self._report_fallback(d, stamp, why, values, "")

    def _budget_s(self, tick) -> float | None:
        """The wall time this tick's solve may take (None: unbounded). On the wall clock the solve runs
        from when the tick's work became due (its state arrived, stamped >= t_k; for a stale solve the
        end of the wait, t_k + dt/2) for guidance.tick_budget_s, and ends before the next tick t_k + dt,
        so a tick the executor reaches late gets what is left and the next one is on time (too little
        left: no solve, a budget cut). With no previous solution to shift (a cut would fly the safe
        command, e.g. the first tick), and on sim time (node.enforce_budget = always), from now."""
        if not self.bounded():
            return None
        budget = self.config.guidance.tick_budget_s
        if self.get_clock().ros_time_is_active or self.loop.fallback.plan is None:
            return budget
        dt = self.loop.dt_ns
        due_ns = tick.t_ns + dt // 2 if tick.stale else max(tick.t_ns, self.loop.state_ns)
        end_ns = min(due_ns + round(budget * 1e9), tick.t_ns + dt)
        return max(end_ns - self._now(), 0) * 1e-9

    def _report_safe(self, d, stamp: int, why: str, values: dict) -> None:
        self.get_logger().error(f"{why}: safe command (hold V_bar, climb to {d.safe.gamma_target_rad:.3f} rad)",
                                throttle_duration_sec=2.0)
        values = dict(values, **{G.STAMP_NS: stamp, G.STATUS: "safe_command",
                                 G.GAMMA_TARGET_RAD: d.safe.gamma_target_rad})
        self._diag(cv.ERROR, f"SAFE COMMAND: {why}", self._counters(values))

    def _publish(self, d, stamp: int) -> None:
        """The decision `d` (fallback.Decision) of this tick: attitude reference, command, thrusts."""
        u, mode, dtheta = d.u, d.mode, float(d.pitch_offset_rad)
        # Last line of defence: nothing non-finite leaves the node (the fallback made u exact for the vehicle).
        if not (np.all(np.isfinite(u)) and math.isfinite(dtheta)):  # pragma: no cover - finite by construction
            raise RuntimeError(f"refusing to publish a non-finite command {u.tolist()} / pitch offset {dtheta}")
        self.mode = mode
        self.commands_published += 1
        self.commands.append((stamp, u.copy()))
        self.command_modes.append((stamp, mode))
        # the attitude first: a lockstep sim advances once the command is in and flies it at this attitude
        self.att_pub.publish(cv.pitch_to_quaternion(self.theta_hold + dtheta, stamp))
        self.cmd_pub.publish(cv.vector_to_wrench(u, stamp, cv.VELOCITY_FRAME))
        # the thrusts at the state the command was made exact at (the held state: fallback.tick's limit state)
        thrust = commanded_thrusts(self.vehicle, self.ocp.limits, self.state, u, dtheta)
        self.thrust_pub.publish(cv.vector_to_wrench(thrust, stamp))

    def _profile_values(self) -> dict:
        """The state solved from against the profile (module docstring), for displays and bags: one
        status carries them all, so a plot of h and h_r over p_x pairs its samples."""
        p_x, h, V_T = (float(v) for v in self.state[:3])
        s = self.session
        h_r = float(reference_altitude(p_x, s.terrain.length_m, s.clearance_m, s.terrain.coefficients))
        out = {G.P_X_M: p_x, G.H_M: h, G.V_T_MPS: V_T, G.H_R_M: h_r, G.CLEARANCE_M: h - (h_r - s.clearance_m)}
        if s.ground is not None:  # the reference flown: h_c above the estimated ground
            out[G.H_R_M] = h_r + float(s.ground.offset_at(p_x))
        floor = s.floor if s.ground is None else s.ground.floor
        if floor is not None:
            out[G.FLOOR_CLEARANCE_M] = h - float(floor.at(p_x))
        return out

    def _publish_prediction(self, sol, stamp: int) -> None:
        if self._pred_buf is None or not np.array_equal(self._pred_t, sol.t):
            self._pred_buf, self._pred_t = cv.PathBuffer(len(sol.t)), sol.t.copy()
            self._pred_offsets = np.rint(sol.t * 1e9).astype(np.int64)  # times of X on the grid
        self.pred_pub.publish(self._pred_buf.fill(sol.X[:, 0], sol.X[:, 1], stamp + self._pred_offsets))

    def _counters(self, values: dict) -> dict:
        """A tick's status values: `values` plus what every tick carries (diag_keys.Guidance.TICK) and, with
        the terrain estimator, its values (Guidance.RANGE_STAMP_NS, Guidance.ESTIMATE, its counters)."""
        out = dict(values, **self.loop.counters.values(), **{
            G.MODE: self.mode, G.SOLVES: self.solves, G.PARAMETER_SET: self.parameter_set,
            G.NODE: self.get_fully_qualified_name(), G.PLAN_IN_FORCE: int(self.session.plan_in_force)})
        if self.fusion is not None:
            out.update(self.fusion.values())
        return out

    def _report_waiting(self) -> None:
        """The WARN diagnostic of a wait for a state or terrain model; in the log only once the wait is
        longer than the expected one (node.wait_warn_after_s: start-up, a survey's next leg)."""
        missing = self.missing()
        now = self._steady.now().nanoseconds
        if not missing:
            self._waiting_since_ns = None
            return
        self._waiting_since_ns = now if self._waiting_since_ns is None else self._waiting_since_ns
        waited_s = (now - self._waiting_since_ns) * 1e-9
        why = "waiting for " + " and ".join(missing) + "; publishing no command"
        if waited_s >= self.settings.wait_warn_after_s:
            self.wait_warnings += 1
            self.get_logger().warning(f"{why} ({waited_s:.0f} s)", throttle_duration_sec=5.0)
        else:
            self.get_logger().debug(why)
        self._diag(cv.WARN, why, {G.SOLVES: self.solves})

    def _diag(self, level, message: str, values: dict) -> None:
        if self.fusion is not None and self.fusion.status[0] == "warn":  # no returns, stuck, DEM mismatch
            level, message = max(level, cv.WARN), f"{message}; {self.fusion.status[1]}"
        self.diag_pub.publish(cv.diagnostic(DIAG_NAME, level, message, values, self._now()))


def _forward(path: str, names) -> None:
    """Read-only attributes of the node that show the state of its core parts (tests and tools read them)."""
    def view(node, name):
        obj = node
        for part in path.split("."):
            obj = getattr(obj, part)
        return getattr(obj, name)

    for name in names:
        setattr(Guidance, name, property(lambda node, n=name: view(node, n)))


_forward("loop", ("state",))
_forward("loop.counters", COUNTER_NAMES)
_forward("session", ("terrain", "clearance_m", "floor", "floor_fn", "path_plan", "plan_pending", "plan_in_force",
                     "ocp", "config", "parameter_updates", "warm"))


def main(argv=None) -> int:
    return run_node(lambda: Guidance(), NAME, argv)


if __name__ == "__main__":
    raise SystemExit(main())
