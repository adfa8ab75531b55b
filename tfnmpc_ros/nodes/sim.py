"""sim: closed-loop vehicle simulator (core Simulator and the VehicleModel of sim.model) as a ROS 2 node.

sim.model = "point_mass" (default, the paper's eq 16-19) or "longitudinal" (the truth model of
core/vehicle/longitudinal.py). The truth model's published state is its `measured_state` (with the seeded
truth.noise_* if set), and its extra states go out on /tfnmpc/truth_state with the same stamp.

Waits for /tfnmpc/terrain_model (L and h_t(0) give the paper's initial state, core
`initial_guidance_state`, with h_c from the model) and, if node.wait_for_guidance, for a command
publisher, node.start_subscribers matched state subscribers and as many /tfnmpc/command subscribers
in the graph (the sim's own included; so 2 = guidance + one observer such as the mission monitor).
Then it integrates with a zero-order hold of
the last /tfnmpc/command (zero = trim before the first one; the truth model's attitude hold tracks the
last /tfnmpc/attitude_reference, theta_hold before the first one) and publishes /tfnmpc/state every
1 / node.publish_rate_hz seconds of sim time, stamped with the sim time of the state.

node.mode:
  realtime     a wall-clock timer advances one publish period per tick; stamps = start time + sim time.
  accelerated  publishes /clock (rosgraph_msgs/Clock, sim time from 0); other nodes use_sim_time.
               Lockstep: at each multiple t_k of guidance.step_s it publishes state(t_k) then
               /clock(t_k) and advances past t_k only after the command stamped t_k arrived, or after
               node.lockstep_timeout_s wall seconds (then it holds the previous command, warns and counts
               it). While it waits it sends the tick's state again every 0.5 wall s, so a guidance
               restarted meanwhile gets it. Event-driven (guard condition), so it shares one
               SingleThreadedExecutor with others.
Map-frame odometry (node.map_odometry): the published state also goes out on /tfnmpc/odometry as
nav_msgs/Odometry in the map frame (REP 105), placed on the terrain model's path (core/mission/leg.py), with the
sensor-data QoS. Survey (node.legs = K >= 1): at the end of each leg but the last, sim time stops until a
terrain model of a different path arrives (plus 0.2 wall s, so the other nodes have it too); then the turn
is flown as core survey.climb_and_hold describes and the next leg starts. Diagnostics add leg, legs_completed,
between_legs and leg_start_ns.
True ground and range sensor (truth.ground_*, range.enabled; core/mission/ground_run.py SimGround): the sim loads
the DEM itself and flies over the true ground along each terrain model's path (starting h_c above it); the laser
altimeter's readings go out on /tfnmpc/range (sensor_msgs/Range, one per beam) at range.rate_hz, just before the
state of the same stamp, computed from the true state (sent again unchanged with a state sent again).
When p_x >= L at a tick (of the last leg) it logs the end, publishes a final diagnostic and sets `finished`
(exit code 0; 1 if sim.max_time_s passed first). Diagnostics: tfnmpc/sim (mode, sim time, lockstep
waits/timeouts) every node.diagnostics_period_s wall seconds.

Realtime command timeout: when no command arrived for node.command_timeout_s (0.3 wall s), the sim flies
the core safe command (fallback.safe_command: hold V_bar, climb) from its own state, with an ERROR
diagnostic, until commands come back.

Node settings (node.*): mode ("realtime"), publish_rate_hz (50.0), lockstep_timeout_s (5.0),
wait_for_guidance (true), start_subscribers (1), diagnostics_period_s (1.0), command_timeout_s (0.3),
history_length (6000: in-process tick history, a ring buffer).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState, Range
from std_msgs.msg import Float64MultiArray

from ..core.guidance.fallback import safe_command
from ..core.guidance.trajectory import initial_guidance_state
from ..core.mission.ground_run import SimGround
from ..core.mission.survey import climb_and_hold
from ..core.params import ConfigError, check_declared, param
from ..core.terrain.dem import DemError
from ..core.terrain.profile import TerrainError, TerrainModel
from ..core.vehicle.range_sensor import RangeSensor
from ..core.vehicle.simulator import Simulator, make_model
from . import convert as cv
from . import diag_keys as dk
from .common import declare_node_parameters, load_node_config, overrides, run_node

NAME = "sim"
DIAG_NAME = dk.SIM
S = dk.Sim
MODES = ("realtime", "accelerated")
START_SETTLE_S = 0.2
REPUBLISH_S = 0.5  # accelerated: a tick's state is sent again after this long (wall) without its command


@dataclass(frozen=True)
class SimNodeSettings:
    SECTION = "node"
    mode: str = param("realtime", "realtime (wall clock) or accelerated (publishes /clock, lockstep)")
    publish_rate_hz: float = param(50.0, "state publish rate (Hz); its period must be whole RK4 sub-steps "
                                         "dividing guidance.step_s", 0.0, 100000.0, lo_open=True)
    lockstep_timeout_s: float = param(5.0, "accelerated: wall s to wait for a tick's command", 0.0, 3600.0,
        lo_open=True)
    wait_for_guidance: bool = param(True, "start only once a command publisher and the state subscribers are "
                                          "matched")
    start_subscribers: int = param(1, "state (and command) subscribers to wait for before starting", 0, 1000)
    diagnostics_period_s: float = param(1.0, "period of the sim diagnostic (wall s)", 0.0, 3600.0, lo_open=True)
    command_timeout_s: float = param(0.3, "realtime: no command for this long (wall s) -> the safe command",
                                     0.0, 3600.0, lo_open=True)
    history_length: int = param(6000, "tick history kept in memory for in-process use (a ring buffer)",
                                1, 10_000_000)
    map_odometry: bool = param(False, "also publish the vehicle as nav_msgs/Odometry in the map frame (REP 105) "
                                      "on /tfnmpc/odometry, sensor-data QoS, on the terrain model's path")
    legs: int = param(0, "0: fly one path, finish at its end; K >= 1: a survey of K legs: at the end of a leg "
                         "wait for the next path's terrain model, fly the turn (climb and hold), go on; "
                         "finish at the end of the K-th", 0, 100000)

    def __post_init__(self) -> None:
        check_declared(self)
        if self.mode not in MODES:
            raise ConfigError(f"node.mode must be one of {MODES}, got {self.mode!r}")


class Sim(Node):
    def __init__(self, *, context=None, parameters: dict | None = None, name: str = NAME, cli_args=None):
        super().__init__(name, context=context, parameter_overrides=overrides(parameters), cli_args=cli_args)
        declare_node_parameters(self, SimNodeSettings)  # nothing changes in flight: all read-only
        self.config, self.settings = load_node_config(self, SimNodeSettings)
        g, s = self.config.guidance, self.config.sim
        model = make_model(self.config)
        self.sim = Simulator(model, g.step_s, s.substeps)
        self._measure = getattr(model, "measured_state", model.guidance_state)
        self._extra = getattr(model, "extra_state", None)
        # Integer bookkeeping in internal steps keeps stamps exact multiples of the RK4 step.
        self.h_ns = cv.s_to_ns(self.sim.h)
        pub_steps = (1.0 / self.settings.publish_rate_hz) / self.sim.h
        self.pub_steps = round(pub_steps)
        if self.pub_steps < 1 or abs(pub_steps - self.pub_steps) > 1e-6 or s.substeps % self.pub_steps:
            raise ConfigError(
                f"node {name}: node.publish_rate_hz = {self.settings.publish_rate_hz} is inconsistent: its "
                f"period must be a whole number of internal steps (guidance.step_s / sim.substeps = "
                f"{self.sim.h} s) that divides guidance.step_s = {g.step_s} s")
        self.pubs_per_tick = s.substeps // self.pub_steps
        self.accelerated = self.settings.mode == "accelerated"
        self.x: np.ndarray | None = None
        self.n = 0                    # internal steps since start
        self.j = 0                    # publish periods since start
        self.t0_ns = 0                # stamp of sim time 0
        self.u = np.zeros(2)          # zero-order hold (trim until the first command)
        self.cmd_ns = -(1 << 62)     # stamp of the held command (none yet)
        # the attitude reference's offset from the truth model's theta_hold (rad), held like u; its stamp
        self.dtheta, self.att_ns = 0.0, -(1 << 62)
        self.theta_hold = getattr(model, "theta_hold", None)  # None: a model without attitude
        self.commands = 0
        self.terrain: TerrainModel | None = None
        self.clearance_m = g.clearance_m
        self.started = self.finished = self.reached_end = False
        self.leg = None               # core.leg.Leg of the terrain model (map frame), if it has one
        self.legs_completed = 0       # survey (node.legs >= 1): legs flown to their end
        self.leg_start_ns = 0         # sim time the current leg started at
        self.between_legs = False     # at the end of a leg, waiting for the next path
        self._finished_leg = None     # (Leg, x_g at its end) of the leg just completed
        self._next_since: float | None = None  # wall time the next leg's model arrived
        self.turns: list[dict] = []   # the transitions flown (survey)
        self.exit_code = 0
        self._ready_since: float | None = None
        self.waiting_ns: int | None = None   # tick stamp the lockstep waits a command for
        self.wait_since = 0.0
        self.lockstep_waits = self.lockstep_timeouts = 0
        self.republished = 0          # states sent again while waiting (a restarted guidance needs one)
        self._last_pub = 0.0
        self._last_sent: list = []  # (publisher, message) of the last state sent (a resend repeats them)
        # (t_k ns, x_k, u applied), in-process use; a ring buffer
        self.ticks: deque[tuple[int, np.ndarray, np.ndarray]] = deque(maxlen=self.settings.history_length)
        self.cmd_wall = -math.inf     # wall time (monotonic s) the held command arrived
        self.command_timeouts = 0     # realtime: periods flown on the safe command
        self.on_safe = False
        self._init_ground(name)

        self.state_pub = self.create_publisher(Odometry, cv.STATE_TOPIC, cv.STREAM_QOS)
        self.map_pub = (self.create_publisher(Odometry, cv.MAP_ODOMETRY_TOPIC, cv.SENSOR_QOS)
                        if self.settings.map_odometry else None)
        self.truth_pub = (self.create_publisher(JointState, cv.TRUTH_STATE_TOPIC, cv.STREAM_QOS)
                          if self._extra is not None else None)
        self.range_pub = (self.create_publisher(Range, cv.RANGE_TOPIC, cv.STREAM_QOS)
                          if self.sensor is not None else None)
        self.clock_pub = self.create_publisher(ClockMsg, cv.CLOCK_TOPIC, cv.CLOCK_QOS) if self.accelerated else None
        self.diag_pub = self.create_publisher(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, 10)
        # the attitude reference before the command: with both waiting, the executor takes them in this order
        self.create_subscription(QuaternionStamped, cv.ATTITUDE_REFERENCE_TOPIC, self._on_attitude, cv.STREAM_QOS)
        self.cmd_sub = self.create_subscription(WrenchStamped, cv.COMMAND_TOPIC, self._on_command, cv.STREAM_QOS)
        self.create_subscription(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, self._on_model, cv.LATCHED_QOS)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._step_gc = self.create_guard_condition(self._accelerated_step)
        self.create_timer(0.05, self._supervise, clock=wall)
        self.create_timer(self.settings.diagnostics_period_s, self._publish_diagnostics, clock=wall)
        self._wall = wall
        self._rt_timer = None
        self.get_logger().info(f"sim ready ({self.settings.mode}, {self.config.sim.model} model, "
                               f"state at {self.settings.publish_rate_hz} Hz); "
                               "waiting for the terrain model")

    def _init_ground(self, name: str) -> None:
        """The true ground (truth.ground_*) and the range sensor (range.enabled): both need the DEM."""
        c = self.config
        self.ground_src = self.sensor = self.ground = None
        self._ranges = None  # (sim time ns, the messages of that reading): sent again with its state
        if not (c.truth.ground_model or c.range.enabled):
            return
        try:
            self.ground_src = SimGround(c)
        except (DemError, ConfigError, OSError) as exc:
            raise ConfigError(f"node {name}: terrain.dem_file / truth.ground_dem_file: {exc}") from None
        if c.range.enabled:
            from ..core.mission.metrics import held_pitch

            self.sensor = RangeSensor(c.range, None)
            self._held_pitch, self._range_dtheta, self._range_att_ns = held_pitch(c), 0.0, -(1 << 62)
            period = self.pub_steps * self.h_ns
            if self.sensor.period_ns % period:
                raise ConfigError(f"node {name}: range.rate_hz = {c.range.rate_hz}: its period must be a whole number "
                                  f"of state periods (1 / node.publish_rate_hz = {period * 1e-9} s)")

    def _ground_for(self, msg: Float64MultiArray, leg) -> bool:
        """The ground along the model's path (true ground, or the DEM for the range sensor); False if bad."""
        if self.ground_src is None:
            return True
        try:
            origin = cv.decode_terrain_origin(msg)
            self.ground = (self.ground_src.along_leg(origin, leg.P) if leg is not None
                           else self.ground_src.along(self.config.terrain.waypoint_array()))
        except (DemError, TerrainError, ValueError) as exc:
            self.get_logger().error(f"ignoring a terrain model whose path is not on the DEM: {exc}")
            return False
        if self.sensor is not None:
            self.sensor.ground_at = self.ground.at
        return True

    def _publish_range(self, stamp: int) -> None:
        """The range sensor's readings at this state, if it reads now (before the state: the estimator has them
        when the state of the tick arrives)."""
        t_ns = self._t_ns()
        if self.sensor is None or self.ground is None or t_ns % self.sensor.period_ns:
            return
        if self._ranges is None or self._ranges[0] != t_ns:
            x_g = self.sim.model.guidance_state(self.x)
            dev = self._range_dtheta if self.theta_hold is None else float(self._extra(self.x)[0]) - self.theta_hold
            readings = self.sensor.read(t_ns // self.sensor.period_ns, float(x_g[0]), float(x_g[1]), dev)
            self._ranges = (t_ns, [cv.reading_to_range(dataclasses.replace(r, stamp_ns=stamp), self.config.range)
                                   for r in readings])
        for m in self._ranges[1]:
            self.range_pub.publish(m)

    # --- inputs ---------------------------------------------------------------------------------
    def _on_model(self, msg: Float64MultiArray) -> None:
        try:
            L, h_c, c = cv.decode_terrain_model(msg)
            model = TerrainModel(length_m=L, coefficients=c)
            leg = cv.decode_terrain_leg(msg)
        except ValueError as exc:
            self.get_logger().error(f"ignoring invalid terrain model: {exc}")
            return
        if (self.settings.map_odometry or self.settings.legs) and leg is None:
            self.get_logger().error("ignoring a terrain model without a map-frame path: node.map_odometry and "
                                    "node.legs need one")
            return
        if not self._ground_for(msg, leg):
            return
        if self.between_legs:
            if np.array_equal(leg.P, self._finished_leg[0].P):
                return  # the finished leg's model again (e.g. a new h_c): still waiting for the next path
            self._next_since = time.monotonic()
        elif self.started:
            self.get_logger().info(f"terrain model updated in flight: L = {L:.1f} m")
        self.terrain, self.clearance_m, self.leg = model, h_c, leg
        if self.sensor is not None:
            self.sensor.terrain_at = model.h_t  # an aimed forward beam looks at the model's ground ahead

    def _on_attitude(self, msg: QuaternionStamped) -> None:
        theta, stamp = cv.quaternion_to_pitch(msg)
        if self.sensor is not None and self.theta_hold is None and stamp >= self._range_att_ns and math.isfinite(theta):
            # the point mass has no attitude: its beams turn with the pitch offset commanded, as in the core loop
            self._range_dtheta, self._range_att_ns = theta - self._held_pitch, stamp
        if stamp < self.att_ns or not math.isfinite(theta) or self.theta_hold is None:
            return  # out of order, invalid, or a model without attitude (the point mass)
        self.dtheta, self.att_ns = theta - self.theta_hold, stamp
        if self.waiting_ns is not None and self._tick_inputs_in(self.waiting_ns):
            self._release()

    def _tick_inputs_in(self, stamp: int) -> bool:
        """Lockstep: the command of the tick stamped `stamp` is in, and so is its attitude reference when
        the guidance sends one (the truth model; a guidance without one is not waited for)."""
        tol = cv.STAMP_TOL_NS
        if self.cmd_ns < stamp - tol:
            return False
        return self.theta_hold is None or self.att_ns < 0 or self.att_ns >= stamp - tol

    def _on_command(self, msg: WrenchStamped) -> None:
        u, stamp = cv.wrench_to_vector(msg)
        if stamp < self.cmd_ns or not np.all(np.isfinite(u)):
            return  # out of order or invalid: keep holding the newer command
        self.u, self.cmd_ns = u, stamp
        self.cmd_wall = time.monotonic()
        if self.on_safe:
            self.on_safe = False
            self.get_logger().info("commands are back: safe command ended")
        self.commands += 1
        if self.waiting_ns is not None and self._tick_inputs_in(self.waiting_ns):
            self._release()

    # --- start / supervision ----------------------------------------------------------------------
    def _ready_to_start(self) -> bool:
        if self.terrain is None:
            return False
        if not self.settings.wait_for_guidance:
            return True
        # Observers (monitor, recorder) must hear the first state *and* the first command: the command
        # subscribers are counted in the graph (it includes the sim's own subscription).
        # With map odometry the guidance listens there, the observers on /tfnmpc/state.
        on_map = self.map_pub is not None
        ready = (self.cmd_sub.get_publisher_count() >= 1
                 and (not on_map or self.map_pub.get_subscription_count() >= 1)
                 and self.state_pub.get_subscription_count() >= self.settings.start_subscribers - on_map
                 and self.count_subscribers(cv.COMMAND_TOPIC) >= self.settings.start_subscribers)
        if not ready:
            self._ready_since = None
            return False
        if self._ready_since is None:
            self._ready_since = time.monotonic()
        return time.monotonic() - self._ready_since >= START_SETTLE_S  # let late endpoint matches land

    def _start(self) -> None:
        cfg = self.config.replace(guidance=dataclasses.replace(self.config.guidance, clearance_m=self.clearance_m))
        x_g = initial_guidance_state(cfg, self.terrain)
        if self.config.truth.ground_model:  # h_c above the true ground, as the core loop starts
            x_g[1] += float(self.ground.at(0.0)) - float(self.terrain.h_t(0.0))
        self.x = self.sim.model.initial_state(x_g)
        self.started = True
        self._system = Clock(clock_type=ClockType.SYSTEM_TIME)
        self.t0_ns = 0 if self.accelerated else self._system.now().nanoseconds
        self.cmd_wall = max(self.cmd_wall, time.monotonic())  # the command timeout runs from the start
        self.get_logger().info(f"start: x0 = {np.round(self.x, 3).tolist()}, L = {self.terrain.length_m:.1f} m")
        self._publish_state()
        if not self._tick() and not self.accelerated:
            # Created now so that state stamps (t0 + sim time) match the wall time they are sent at.
            self._rt_timer = self.create_timer(1.0 / self.settings.publish_rate_hz, self._realtime_step,
                                               clock=self._wall)

    def _supervise(self) -> None:
        if self.finished:
            return
        if not self.started:
            if self._ready_to_start():
                self._start()
            return
        if self._next_since is not None and time.monotonic() - self._next_since >= START_SETTLE_S:
            self._next_since = None  # the others have had the new model as long as at the start
            self._start_next_leg()
            return
        if self.waiting_ns is not None and time.monotonic() - self._last_pub > REPUBLISH_S:
            # A guidance restarted while we wait has not seen the state of this tick: send it again, the
            # same messages (a new measurement would draw new noise: another state with the same stamp)
            self._last_pub = time.monotonic()
            for pub, msg in self._last_sent:
                pub.publish(msg)
            self.republished += 1
        if self.waiting_ns is not None and time.monotonic() - self.wait_since > self.settings.lockstep_timeout_s:
            self.lockstep_timeouts += 1
            self.get_logger().warning(
                f"no command stamped t = {self.waiting_ns * 1e-9:.3f} s within node.lockstep_timeout_s = "
                f"{self.settings.lockstep_timeout_s} s; holding the previous command "
                f"(timeouts: {self.lockstep_timeouts})")
            self._release()

    # --- stepping -------------------------------------------------------------------------------
    def _t_ns(self) -> int:
        return self.n * self.h_ns

    def _publish_state(self) -> None:
        self._last_pub = time.monotonic()
        stamp = self.t0_ns + self._t_ns()
        self._publish_range(stamp)
        measured = self._measure(self.x)
        sent = [(self.state_pub, cv.state_to_odometry(measured, stamp))]
        if self.map_pub is not None:
            r, v = self.leg.map_state(measured)
            sent.append((self.map_pub, cv.map_state_to_odometry(r, v, self.leg.heading_at(measured[0]), stamp)))
        if self.truth_pub is not None:
            from ..core.vehicle.longitudinal import EXTRA_NAMES

            sent.append((self.truth_pub, cv.truth_state_to_msg(EXTRA_NAMES, self._extra(self.x), stamp)))
        if self.clock_pub is not None:
            clock = ClockMsg()
            clock.clock = cv.ns_to_time(stamp)
            sent.append((self.clock_pub, clock))
        for pub, msg in sent:
            pub.publish(msg)
        self._last_sent = sent  # what a resend sends again

    def _advance(self) -> None:
        # the truth model's attitude hold tracks theta_hold + dtheta (u[2]); the point mass ignores it
        self.x = self.sim.advance(self.x, np.append(self.u, self.dtheta), self.pub_steps * self.sim.h)
        self.n += self.pub_steps
        self.j += 1
        self._publish_state()

    def _tick(self) -> bool:
        """At a multiple of dt: check the end, then (accelerated) wait for the command. True if finished."""
        if self.j % self.pubs_per_tick:
            return False
        x_g = self.sim.model.guidance_state(self.x)
        t_s = self._t_ns() * 1e-9
        if x_g[0] >= self.terrain.length_m:
            where = f"p_x = {x_g[0]:.2f} m >= L = {self.terrain.length_m:.2f} m at t = {t_s:.2f} s"
            if self.settings.legs and self.legs_completed + 1 < self.settings.legs:
                self._end_leg(x_g, where)
                return True
            self.legs_completed += bool(self.settings.legs)
            self._finish(True, f"end of {'the last leg' if self.settings.legs else 'path'} reached: {where}")
            return True
        if t_s >= self.config.sim.max_time_s - 1e-9:
            self._finish(False, f"sim.max_time_s = {self.config.sim.max_time_s} s passed at p_x = {x_g[0]:.1f} m")
            return True
        if self.accelerated:
            stamp = self.t0_ns + self._t_ns()
            if self._tick_inputs_in(stamp):
                self._release()
            else:
                self.waiting_ns, self.wait_since = stamp, time.monotonic()
                self.lockstep_waits += 1
        return False

    def _end_leg(self, x_g, where: str) -> None:
        """Survey: the end of a leg. Sim time stops until the next path's terrain model arrives."""
        self.legs_completed += 1
        self.between_legs = True
        self._finished_leg = (self.leg, x_g.copy())
        if self._rt_timer is not None:
            self._rt_timer.cancel()
            self._rt_timer = None
        self.get_logger().info(f"leg {self.legs_completed} of {self.settings.legs} done: {where}; "
                               "waiting for the next path")
        self._publish_diagnostics()

    def _start_next_leg(self) -> None:
        """The turn to the next leg (core survey.climb_and_hold); sim time advances by its duration in
        whole guidance ticks, and the next leg starts where it ends."""
        leg, x_end = self._finished_leg
        gap_m, duration_s, x_g = climb_and_hold(leg.point_at(x_end[0]), self.leg.point_at(0.0), x_end,
                                                float(self.terrain.h_t(0.0)) + self.clearance_m)
        tick_steps = self.pubs_per_tick * self.pub_steps
        steps = tick_steps * max(1, math.ceil(duration_s / (tick_steps * self.sim.h)))
        if not self.accelerated:  # wall time passed while waiting: the next leg's first state is stamped now
            self.t0_ns = self._system.now().nanoseconds - (self._t_ns() + steps * self.h_ns)
            self.cmd_wall = max(self.cmd_wall, time.monotonic())  # the command timeout runs from the start
        self.n += steps
        self.j += steps // self.pub_steps
        self.x = self.sim.model.initial_state(x_g)
        self.between_legs = False
        self.leg_start_ns = self.t0_ns + self._t_ns()
        self.turns.append({"after_leg": self.legs_completed, "gap_m": gap_m, "duration_s": steps * self.sim.h,
                           "altitude_m": float(x_g[1]), "speed_mps": float(x_g[2])})
        self.get_logger().info(f"turn to leg {self.legs_completed + 1}: {gap_m:.0f} m gap in "
                               f"{steps * self.sim.h:.1f} s "
                               f"at {x_g[1]:.1f} m; start at t = {self._t_ns() * 1e-9:.2f} s")
        self._publish_diagnostics()
        if self.clock_pub is not None:  # the clock's jump first: a state ahead of the others' clock is rejected
            self.clock_pub.publish(ClockMsg(clock=cv.ns_to_time(self.t0_ns + self._t_ns())))
        self._publish_state()
        if not self._tick() and not self.accelerated:
            self._rt_timer = self.create_timer(1.0 / self.settings.publish_rate_hz, self._realtime_step,
                                               clock=self._wall)
        elif self.accelerated and self.waiting_ns is None:
            self._step_gc.trigger()

    def _release(self) -> None:
        """Command for the current tick known (or timed out): record it and go on."""
        self.waiting_ns = None
        self.ticks.append((self._t_ns(), self.sim.model.guidance_state(self.x), self.u.copy()))
        self._step_gc.trigger()

    def _accelerated_step(self) -> None:
        if self.finished or self.waiting_ns is not None or not self.started or self.between_legs:
            return
        self._advance()
        if self.j % self.pubs_per_tick == 0:
            if self._tick() or self.waiting_ns is not None:
                return
        else:
            self._step_gc.trigger()

    def _realtime_step(self) -> None:
        # Catch up to the wall clock: a late timer (busy executor) must not make sim time lag.
        due = (self._system.now().nanoseconds - self.t0_ns) // (self.pub_steps * self.h_ns)
        while not self.finished and not self.between_legs and self.j < due:
            self._check_command_timeout()
            if self.j % self.pubs_per_tick == 0:
                self.ticks.append((self._t_ns(), self.sim.model.guidance_state(self.x), self.u.copy()))
            self._advance()
            self._tick()

    def _check_command_timeout(self) -> None:
        """Realtime: no command for node.command_timeout_s (wall) -> the core safe command, ERROR."""
        if time.monotonic() - self.cmd_wall <= self.settings.command_timeout_s:
            return
        self.u = safe_command(self.sim.model.guidance_state(self.x), self.config.vehicle).u
        self.command_timeouts += 1
        if not self.on_safe:
            self.on_safe = True
            self.get_logger().error(f"no command for node.command_timeout_s = {self.settings.command_timeout_s} s: "
                                    "flying the safe command (hold V_bar, climb)")
            self._publish_diagnostics()

    def _finish(self, reached: bool, message: str) -> None:
        self.finished, self.reached_end = True, reached
        self.exit_code = 0 if reached else 1
        if self._rt_timer is not None:
            self._rt_timer.cancel()
        (self.get_logger().info if reached else self.get_logger().error)(message)
        self._publish_diagnostics(final=message)

    def _publish_diagnostics(self, final: str | None = None) -> None:
        values = {"mode": self.settings.mode, "sim_time_s": self._t_ns() * 1e-9, "started": self.started,
                  S.FINISHED: self.finished, S.REACHED_END: self.reached_end,
                  "lockstep_waits": self.lockstep_waits, "lockstep_timeouts": self.lockstep_timeouts,
                  "commands_received": self.commands, "command_timeouts": self.command_timeouts,
                  "safe_command": self.on_safe}
        if self.settings.legs:
            values.update({S.LEG: self.legs_completed - self.between_legs, S.LEGS: self.settings.legs,
                           S.LEGS_COMPLETED: self.legs_completed, S.BETWEEN_LEGS: self.between_legs,
                           S.LEG_START_NS: self.leg_start_ns})
        if self.x is not None:
            x_g = self.sim.model.guidance_state(self.x)
            values.update({S.P_X_M: float(x_g[0]), S.H_M: float(x_g[1])})
        if final is not None:
            level, message = (cv.OK if self.reached_end else cv.ERROR), final
        elif not self.started:
            missing = "terrain model" if self.terrain is None else "guidance / state subscribers"
            level, message = cv.WARN, f"waiting for {missing}"
        elif self.on_safe:
            level, message = cv.ERROR, f"SAFE COMMAND: no command for {self.settings.command_timeout_s} s"
        else:
            level = cv.WARN if self.lockstep_timeouts else cv.OK
            message = "running" + (f" ({self.lockstep_timeouts} lockstep timeouts)" if self.lockstep_timeouts else "")
        self.diag_pub.publish(cv.diagnostic(DIAG_NAME, level, message, values,
                                            self.t0_ns + self._t_ns() if self.started else 0))


def main(argv=None) -> int:
    return run_node(lambda: Sim(), NAME, argv)


if __name__ == "__main__":
    raise SystemExit(main())
