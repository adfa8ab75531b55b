"""A model of an autopilot's response to position / velocity setpoints: the altitude and airspeed loops of
the loopback MAVLink vehicle (app/mavlink_vehicle.py), turning each setpoint into the pseudo-controls the
vehicle models fly (the point mass, eq 16-19, or the truth model, core/vehicle/longitudinal.py).

Math names:
  x = [p_x, h, V_T, gamma]     the vehicle's state along the path (m, m, m/s, rad)
  t_s, p_s, h_s                the latest setpoint's arrival time (s), position along the path and altitude (m)
  v_s, w_s, a_x, a_z           its feed-forward velocity along the path and up (m/s) and acceleration (m/s^2;
                               0 when the setpoint's type mask ignores it)
  p_c, h_c, v_c, w_c           the setpoint carried forward to time t with its own velocity and acceleration
                               (h_c = h_s + w_s (t - t_s) + a_z (t - t_s)^2 / 2, ...), at most
                               setpoint_timeout_s
  V_s = hypot(v_c, w_c), gamma_s = atan2(w_c, v_c)   the setpoint's speed and flight-path angle, and their
  dV_s = (v_c a_x + w_c a_z) / V_s, dgamma_s = (v_c a_z - w_c a_x) / V_s^2   rates (kinematics)
  gamma_c = asin((w_c + k_h (h_c - h)) / V_T)        the altitude loop's flight-path command,
                               clamped to +-gamma_max
  V_c = V_s + k_p (p_c - p_x)  the airspeed loop's command: the feed-forward speed plus the along-track
                               position error, clamped to [V_min, V_max]
  u1 = m (k_V (V_c - V_T) + dV_s),  u2 = m V_T (k_g (gamma_c - gamma) + dgamma_s)
                               eq (18)-(19) solved for the forces that give those rates, clamped to the
                               input bounds of eq (26)-(27)
The altitude loop is a second-order loop in the altitude error with natural frequency sqrt(k_g k_h) and
damping k_g / (2 sqrt(k_g k_h)) (about 1.8 rad/s and 1.1 with the defaults), as an energy or altitude
controller of an autopilot tuned for a small airframe; the airspeed loop a first-order lag 1 / k_V.

Failsafe: with no setpoint for setpoint_timeout_s, or outside the guided mode, the model holds the
altitude and the flight-path angle it has then (level, V_bar), like an autopilot's loiter or hold
mode seen along the path. The lateral loop is perfect: the vehicle stays on the path's track.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import VehicleParams
from .point_mass import input_bounds


@dataclass(frozen=True)
class LoopGains:
    k_h: float = 0.8          # 1/s: altitude error -> climb rate
    k_g: float = 4.0          # 1/s: flight-path angle error -> its rate
    k_V: float = 1.0          # 1/s: airspeed error -> acceleration
    k_p: float = 0.1          # 1/s: along-track position error -> airspeed
    gamma_max_rad: float = 0.35
    setpoint_timeout_s: float = 1.0


class AutopilotLoops:
    """The loops of module docstring for one vehicle; `command(t, x)` -> u = [u1, u2]."""

    def __init__(self, vehicle: VehicleParams, gains: LoopGains = LoopGains()):
        self.vehicle, self.gains = vehicle, gains
        self.u_lo, self.u_hi = input_bounds(vehicle)
        self.t_s = None             # arrival of the latest setpoint (s)
        self.sp = None              # (p_s, h_s, v_s, w_s, a_x, a_z)
        self.hold = None            # (h, V) held in the failsafe
        self.setpoints = 0

    def setpoint(self, t_s: float, p_s: float, h_s: float, v_s: float, w_s: float, a_x: float = 0.0,
                 a_z: float = 0.0) -> None:
        self.t_s = float(t_s)
        self.sp = tuple(float(v) for v in (p_s, h_s, v_s, w_s, a_x, a_z))
        self.hold = None
        self.setpoints += 1

    def active(self, t_s: float) -> bool:
        return self.sp is not None and t_s - self.t_s <= self.gains.setpoint_timeout_s

    def command(self, t_s: float, x, guided: bool = True) -> np.ndarray:
        p_x, h, V, gamma = (float(v) for v in x)
        g, veh = self.gains, self.vehicle
        if guided and self.active(t_s):
            p_s, h_s, v_s, w_s, a_x, a_z = self.sp
            age = t_s - self.t_s
            p_c, h_c = p_s + (v_s + 0.5 * a_x * age) * age, h_s + (w_s + 0.5 * a_z * age) * age
            v_c, w_c = v_s + a_x * age, w_s + a_z * age
            V_s = max(math.hypot(v_c, w_c), 1.0)
            dV_ff, dg_ff = (v_c * a_x + w_c * a_z) / V_s, (v_c * a_z - w_c * a_x) / V_s ** 2
        else:  # failsafe: hold the altitude of the moment, level at V_bar
            if self.hold is None:
                self.hold = h
            h_c, w_c, V_s = self.hold, 0.0, veh.nominal_speed_mps
            p_c, dV_ff, dg_ff = None, 0.0, 0.0
        V = max(V, 1.0)
        s = (w_c + g.k_h * (h_c - h)) / V
        gamma_c = max(min(math.asin(max(min(s, 1.0), -1.0)), g.gamma_max_rad), -g.gamma_max_rad)
        V_c = V_s + (g.k_p * (p_c - p_x) if p_c is not None else 0.0)
        V_c = max(min(V_c, veh.max_speed_mps), veh.min_speed_mps)
        m = veh.mass_kg
        u = np.array([m * (g.k_V * (V_c - V) + dV_ff), m * V * (g.k_g * (gamma_c - gamma) + dg_ff)])
        return np.clip(u, self.u_lo, self.u_hi)
