"""The loopback MAVLink vehicle: the sim's vehicle model behind a MAVLink endpoint, flown by a model of an
autopilot's altitude and airspeed loops (core/vehicle/autopilot_loops.py) from the setpoints it receives.

  python -m tfnmpc_ros.app.mavlink_vehicle [--ros-args] [--params-file F]... --connection udpout:127.0.0.1:14550
      [--autopilot ardupilot|px4] [--position-rate-hz 50] [--heartbeat-hz 1] [--arm-on-link] [--out FILE.json]

It flies sim.model (point_mass or longitudinal, with its wind and noise) along the path of terrain.waypoints,
from the sim's start state, in real time. It answers as an autopilot does: HEARTBEAT (armed, the mode:
GUIDED of ArduPlane on a VTOL tilt-rotor, or PX4's OFFBOARD; at --heartbeat-hz and at once on a change),
GLOBAL_POSITION_INT (AMSL altitude, EGM96), ATTITUDE, VFR_HUD (airspeed) and a downward DISTANCE_SENSOR
(height above the DEM) at --position-rate-hz (the last two at a fifth of it, or as MAV_CMD_SET_MESSAGE_INTERVAL
asks), and POSITION_TARGET_GLOBAL_INT echoing each setpoint it takes. It takes SET_POSITION_TARGET_GLOBAL_INT in
MAV_FRAME_GLOBAL_INT (AMSL) or MAV_FRAME_GLOBAL_TERRAIN_ALT_INT (above the DEM: its terrain database is the
DEM) while armed and guided, rejecting and counting any other frame or a value out of range; the pitch of
SET_ATTITUDE_TARGET becomes the truth model's pitch-hold reference (its thrust is ignored: the model's own
allocation makes the thrusts). MAV_CMD_COMPONENT_ARM_DISARM and MAV_CMD_DO_SET_MODE / SET_MODE change arming
and mode, as a pilot or ground station would.

Time stands still at the start state until the vehicle is armed and guided (--arm-on-link does that at the
first HEARTBEAT of a companion or ground station, as a pilot switching to the guided mode), then runs on the
wall clock; outside the guided mode, or without setpoints for a second, the loops hold altitude (the failsafe
of core/vehicle/autopilot_loops.py). At p_x >= L it writes --out (the flown track's metrics as `tfnmpc run`
computes them, core/mission/metrics.py, and the arrival times of the setpoints) and exits 0; 1 when
sim.max_time_s passes first or the run goes below h_min.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from ..core.mission import autopilot as ap
from ..core.params import ConfigError, load_config

EXTRA_RATE_DIVISOR = 5
CONTROL_PERIOD_S = 0.02     # the autopilot loops' rate, 50 Hz
VELOCITY_IGNORED, ACCELERATION_IGNORED = 8 | 16 | 32, 64 | 128 | 256  # POSITION_TARGET_TYPEMASK bits


def mavutil():
    """pymavlink's mavutil, speaking MAVLink 2."""
    import os

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil as mu

    return mu


def parse_args(argv):
    p = argparse.ArgumentParser(prog="mavlink_vehicle", description=__doc__.splitlines()[0])
    p.add_argument("--params-file", action="append", default=[], type=Path, help="params files (repeatable)")
    p.add_argument("--connection", default="udpout:127.0.0.1:14550", help="pymavlink connection string")
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot")
    p.add_argument("--position-rate-hz", type=float, default=50.0)
    p.add_argument("--heartbeat-hz", type=float, default=1.0)
    p.add_argument("--arm-on-link", action="store_true", help="arm and enter the guided mode at the first "
                                                              "companion / ground station HEARTBEAT")
    p.add_argument("--system-id", type=int, default=1)
    p.add_argument("--out", type=Path, default=None, help="JSON of the run (metrics, setpoint arrivals, counts)")
    args, _rest = p.parse_known_args([a for a in argv if a != "--ros-args"])
    return args


class Modes:
    """The guided and the hold mode of the autopilot flavour: (base_mode flags, custom_mode, type)."""

    def __init__(self, mu, autopilot: str):
        m = mu.mavlink
        self.mu, self.type = mu, m.MAV_TYPE_VTOL_TILTROTOR
        self.autopilot = m.MAV_AUTOPILOT_PX4 if autopilot == "px4" else m.MAV_AUTOPILOT_ARDUPILOTMEGA
        if autopilot == "px4":
            self.by_name = {name: (v[1] << 16) | (v[2] << 24) for name, v in mu.px4_map.items()}
            self.guided, self.hold = "OFFBOARD", "POSCTL"
        else:
            self.by_name = mu.mode_mapping_byname(self.type)
            self.guided, self.hold = "GUIDED", "LOITER"

    def custom(self, name: str) -> int:
        return int(self.by_name[name])

    def name(self, custom_mode: int) -> str | None:
        return next((n for n, v in self.by_name.items() if v == custom_mode), None)


class Vehicle:
    def __init__(self, config, args):
        from ..core.guidance.trajectory import initial_guidance_state
        from ..core.mission.leg import leg_in_map, map_origin
        from ..core.terrain.profile import fit_terrain, load_terrain_dem
        from ..core.vehicle.autopilot_loops import AutopilotLoops
        from ..core.vehicle.simulator import Simulator, make_model

        self.config, self.args = config, args
        tp = config.terrain
        self.dem, plan = load_terrain_dem(tp, config.base_dir)
        self.datum = plan.model_datum
        ap.check_model_datum(self.datum)
        self.fit = fit_terrain(self.dem, tp.waypoint_array(), tp.num_samples, tp.order, tp.check_spacing_m)
        origin = map_origin(self.dem)
        self.leg = leg_in_map(self.dem, origin, self.fit.path.waypoints, self.fit.model.length_m)
        self.geo = ap.GeoFrame(self.dem, origin)
        self.model = make_model(config)
        self.sim = Simulator(self.model, config.guidance.step_s, config.sim.substeps)
        self.steps = max(1, round(CONTROL_PERIOD_S / self.sim.h))
        self.x = self.model.initial_state(initial_guidance_state(config, self.fit.model))
        self.loops = AutopilotLoops(config.vehicle)
        self.theta_hold = getattr(self.model, "theta_hold", None)
        self.dtheta = 0.0
        self.mu = mavutil()
        self.mav = self.mu.mavlink_connection(args.connection, source_system=args.system_id, source_component=1)
        self.modes = Modes(self.mu, args.autopilot)
        self.armed, self.mode = False, self.modes.hold
        self.t_sim, self.started, self.t0 = 0.0, False, None
        self.log_t, self.log_x, self.log_u = [0.0], [self.guidance_state()], []
        self.u = np.zeros(2)
        self.arrivals, self.counts = [], {"setpoints": 0, "attitude_targets": 0, "rejected": 0, "failsafe_steps": 0}
        self.rates = {33: args.position_rate_hz, 30: args.position_rate_hz,
                      74: args.position_rate_hz / EXTRA_RATE_DIVISOR, 132: args.position_rate_hz / EXTRA_RATE_DIVISOR}
        self.next_send = {k: 0.0 for k in self.rates}
        self.next_heartbeat = 0.0
        self.boot = time.monotonic()

    # --- state -> telemetry ---------------------------------------------------------------------------
    def guidance_state(self) -> np.ndarray:
        return self.model.guidance_state(self.x)

    def _ground_rates(self, x_g) -> tuple[float, float]:
        wind = getattr(self.model, "wind", None)
        W_x, W_h = wind.at(float(x_g[0]))[:2] if wind is not None else (0.0, 0.0)
        return x_g[2] * math.cos(x_g[3]) + W_x, x_g[2] * math.sin(x_g[3]) + W_h

    def _where(self):
        """(lat, lon, H (AMSL), v_NED, measured guidance state) of the vehicle."""
        measured = getattr(self.model, "measured_state", self.model.guidance_state)(self.x)
        r, _v = self.leg.map_state(measured)
        lat, lon = (float(v) for v in self.geo.to_latlon(r[0], r[1]))
        H = float(ap.model_to_amsl(measured[1], lat, lon, self.datum))
        along, up = self._ground_rates(measured)
        tangent = self.leg.t[self.leg._segment(measured[0])]
        v_ned = ap.velocity_map_to_ned([*(along * tangent), up])
        return lat, lon, H, v_ned, measured

    def _boot_ms(self) -> int:
        return int((time.monotonic() - self.boot) * 1000)

    def send_telemetry(self, now: float) -> None:
        m = self.mav.mav
        if now >= self.next_heartbeat:
            self.heartbeat()
            self.next_heartbeat = now + 1.0 / self.args.heartbeat_hz
        due = [k for k, t in self.next_send.items() if now >= t and self.rates[k] > 0]
        if not due:
            return
        lat, lon, H, v_ned, x_m = self._where()
        yaw = 0.5 * math.pi - self.leg.heading_at(x_m[0])
        pitch = float(self.model.extra_state(self.x)[0]) if hasattr(self.model, "extra_state") else float(x_m[3])
        for k in due:
            self.next_send[k] = max(self.next_send[k] + 1.0 / self.rates[k], now)
            if k == 33:
                m.global_position_int_send(self._boot_ms(), int(round(lat * 1e7)), int(round(lon * 1e7)),
                                           int(round(H * 1e3)), int(round((x_m[1] - self.log_x[0][1]) * 1e3)),
                                           *(int(round(v * 100)) for v in v_ned), int(math.degrees(yaw) % 360 * 100))
            elif k == 30:
                m.attitude_send(self._boot_ms(), 0.0, pitch, yaw, 0.0, 0.0, 0.0)
            elif k == 74:
                m.vfr_hud_send(float(x_m[2]), float(math.hypot(v_ned[0], v_ned[1])), int(math.degrees(yaw) % 360),
                               0, H, float(-v_ned[2]))
            else:
                above = float(x_m[1] - self.geo.terrain_height(lat, lon))
                cm = int(round(min(max(above, 0.2), 100.0) * 100))
                m.distance_sensor_send(self._boot_ms(), 20, 10000, cm, 0, 0, ap.DOWNWARD, 0)

    def heartbeat(self) -> None:
        flags = self.mu.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            self.mu.mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.mav.mav.heartbeat_send(self.modes.type, self.modes.autopilot, flags, self.modes.custom(self.mode),
                                    self.mu.mavlink.MAV_STATE_ACTIVE)

    # --- commands -> the vehicle ----------------------------------------------------------------------
    def guided(self) -> bool:
        return self.armed and self.mode == self.modes.guided

    def handle(self, msg, now: float) -> None:
        kind = msg.get_type()
        m = self.mu.mavlink
        if kind == "HEARTBEAT" and self.args.arm_on_link and not self.started and not self.armed \
                and msg.autopilot == m.MAV_AUTOPILOT_INVALID and msg.system_status == m.MAV_STATE_ACTIVE:
            self.set_state(True, self.modes.guided)  # the companion is ready: the pilot hands over
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            self.take_setpoint(msg, now)
        elif kind == "SET_ATTITUDE_TARGET" and self.guided() and self.theta_hold is not None:
            w, x, y, z = msg.q
            self.dtheta = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))) - self.theta_hold
            self.counts["attitude_targets"] += 1
        elif kind == "COMMAND_LONG":
            self.command(msg)
        elif kind == "SET_MODE" and self.modes.name(msg.custom_mode):
            self.set_state(self.armed, self.modes.name(msg.custom_mode))

    def command(self, msg) -> None:
        m = self.mu.mavlink
        result = m.MAV_RESULT_ACCEPTED
        if msg.command == m.MAV_CMD_COMPONENT_ARM_DISARM:
            self.set_state(msg.param1 > 0.5, self.mode)
        elif msg.command == m.MAV_CMD_DO_SET_MODE and self.modes.name(int(msg.param2)):
            self.set_state(self.armed, self.modes.name(int(msg.param2)))
        elif msg.command == m.MAV_CMD_SET_MESSAGE_INTERVAL and int(msg.param1) in self.rates:
            self.rates[int(msg.param1)] = 1e6 / msg.param2 if msg.param2 > 0 else 0.0
        else:
            result = m.MAV_RESULT_UNSUPPORTED
        self.mav.mav.command_ack_send(msg.command, result)

    def set_state(self, armed: bool, mode: str) -> None:
        if (armed, mode) != (self.armed, self.mode):
            self.armed, self.mode = armed, mode
            self.heartbeat()  # at once, as autopilots report a change of mode or arming

    def take_setpoint(self, msg, now: float) -> None:
        self.arrivals.append(now)
        try:
            if msg.coordinate_frame not in ap.ALTITUDE_FRAMES.values():
                raise ap.MessageRejected("wrong_frame", f"frame {msg.coordinate_frame}")
            v = ap.velocity_ned_to_map([msg.vx, msg.vy, msg.vz])
            if not (np.all(np.isfinite(v)) and math.isfinite(msg.alt)):
                raise ap.MessageRejected("non_finite", "velocity or altitude")
            pos = ap.global_position(msg.lat_int, msg.lon_int, int(msg.alt * 1e3), 0, 0, 0)
        except ap.MessageRejected:
            self.counts["rejected"] += 1
            return
        if not self.guided():
            return  # an autopilot outside its guided mode does not fly setpoints
        e, n = (float(c) for c in self.geo.to_map(pos.lat, pos.lon))
        if msg.coordinate_frame == ap.FRAME_TERRAIN_INT:
            h = msg.alt + float(self.geo.terrain_height(pos.lat, pos.lon))
        else:
            h = float(ap.amsl_to_model(msg.alt, pos.lat, pos.lon, self.datum))
        ignore = msg.type_mask
        v = v if not ignore & VELOCITY_IGNORED else np.zeros(3)
        a = ap.velocity_ned_to_map([msg.afx, msg.afy, msg.afz]) if not ignore & ACCELERATION_IGNORED else np.zeros(3)
        state = self.leg.project([e, n, h - self.geo.origin[2]], v)
        tangent = self.leg.t[state.segment]
        along = float(np.dot(v[:2], tangent)) * self.leg.kappa if np.any(v) else self.config.vehicle.nominal_speed_mps
        a_along = float(np.dot(a[:2], tangent)) * self.leg.kappa if np.all(np.isfinite(a)) else 0.0
        self.loops.setpoint(self.t_sim, state.p_x, h, along, float(v[2]), a_along,
                            float(a[2]) if math.isfinite(a[2]) else 0.0)
        self.counts["setpoints"] += 1
        self.mav.mav.position_target_global_int_send(self._boot_ms(), msg.coordinate_frame, msg.type_mask,
                                                     msg.lat_int, msg.lon_int, msg.alt, msg.vx, msg.vy, msg.vz,
                                                     0, 0, 0, 0, 0)

    # --- the run --------------------------------------------------------------------------------------
    def step(self, now: float) -> None:
        if not self.started:
            if not self.guided():
                return
            self.started, self.t0 = True, now
        tick = self.config.guidance.step_s
        while self.t_sim + self.steps * self.sim.h <= now - self.t0 + 1e-9:
            guided = self.guided()
            self.counts["failsafe_steps"] += not (guided and self.loops.active(self.t_sim))
            self.u = self.loops.command(self.t_sim, self.guidance_state(), guided)
            u = np.append(self.u, self.dtheta) if self.theta_hold is not None else self.u
            self.x = self.sim.advance(self.x, u, self.steps * self.sim.h)
            self.t_sim += self.steps * self.sim.h
            if self.t_sim + 1e-9 >= len(self.log_t) * tick:
                self.log_t.append(self.t_sim)
                self.log_x.append(self.guidance_state())
                self.log_u.append(self.u.copy())

    def done(self) -> str | None:
        if self.guidance_state()[0] >= self.fit.model.length_m:
            return "end"
        return "timeout" if self.t_sim >= self.config.sim.max_time_s else None

    def run(self) -> int:
        while (why := self.done()) is None:
            now = time.monotonic()
            while (msg := self.mav.recv_match(blocking=False)) is not None:
                self.handle(msg, now)
            self.step(now)
            self.send_telemetry(now)
            time.sleep(0.002)
        return self.finish(why)

    def finish(self, why: str) -> int:
        from ..core.guidance.trajectory import RunLog
        from ..core.mission.metrics import format_metrics, metrics_for_run
        from ..core.mission.outcome import terrain_failures

        n = len(self.log_u)
        log = RunLog(t=np.array(self.log_t[:n + 1]), x=np.array(self.log_x[:n + 1]),
                     u=np.array(self.log_u).reshape(-1, 2),
                     solve_time_s=np.full(n, np.nan), iterations=np.zeros(n, int), success=np.ones(n, bool),
                     status=["mavlink"] * n, reached_end=why == "end")
        metrics = metrics_for_run(log, self.fit, self.config)
        print("mavlink vehicle metrics:\n" + format_metrics(metrics), flush=True)
        if self.args.out is not None:
            self.args.out.parent.mkdir(parents=True, exist_ok=True)
            doc = {"metrics": metrics, "counts": self.counts, "model": self.config.sim.model,
                   "setpoint_arrivals_s": self.arrivals,
                   "track": {"t_s": log.t.tolist(), "p_x_m": log.x[:, 0].tolist(), "h_m": log.x[:, 1].tolist(),
                             "h_r_m": (self.fit.model.h_t(log.x[:, 0]) + self.config.guidance.clearance_m).tolist()}}
            self.args.out.write_text(json.dumps(doc, default=float) + "\n")
        bad = "; ".join(terrain_failures(metrics))
        if bad:
            print(f"mavlink vehicle: FAILED: {bad}", flush=True)
        return 0 if why == "end" and not bad else 1


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        vehicle = Vehicle(load_config(args.params_file), args)
    except (ConfigError, ValueError, OSError) as exc:
        print(f"mavlink_vehicle: {exc}", file=sys.stderr)
        return 2
    print(f"mavlink vehicle ({vehicle.config.sim.model}, {args.autopilot}) on {args.connection}: waiting to be "
          f"armed in {vehicle.modes.guided}", flush=True)
    try:
        return vehicle.run()
    except KeyboardInterrupt:
        return 130
    finally:
        vehicle.mav.close()


if __name__ == "__main__":
    raise SystemExit(main())
