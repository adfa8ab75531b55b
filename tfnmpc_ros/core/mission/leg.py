"""A vehicle state in a local ENU map frame (REP 105) projected onto a survey leg.

The guidance is longitudinal: it needs [p_x, h, V_T, gamma] along the path it flies. An autopilot
reports position and velocity in a local map frame instead (nav_msgs/Odometry, x east, y north, z up,
with a geographic origin). This module turns one into the other for a leg given as a horizontal
polyline in the same map frame.

Math names:
  P_i          leg vertices (E, N) in metres, i = 0 .. n; segment i runs from P_i to P_{i+1}
  l_i, s_i     length of segment i and the arclength of P_i along the leg (s_0 = 0, L = s_n)
  t_i, n_i     unit tangent of segment i and its left normal n_i = [-t_N, t_E]
  r, v         vehicle position (E, N, U) and velocity (m/s) in the map frame
  q            orientation quaternion [x, y, z, w] (body to map)
  p_x          along-leg distance of the closest point of the leg to r (s_i + tau on segment i);
               before the start and past the end it continues along the first / last segment
               (negative, or beyond L), so a vehicle approaching or leaving a leg has a defined p_x
  e_y          cross-track distance: signed, positive to the left of the direction of travel
  h            altitude: r_U + h_0, the altitude of the map origin above the DEM's vertical datum
  kappa        L / s_n: the fitted path's length L (measured in the DEM's own local frame about the
               path, core/terrain/profile.py) over the leg's length in the map frame; p_x is scaled by it, so
               the leg's ends are p_x = 0 and L whatever the map projection (kappa - 1 <= 2e-3 on the
               bundled DEM)
  v_a          along-track speed v . t_i of the segment of the closest point
  V_T, gamma   speed and flight-path angle in the leg's vertical plane: V_T = hypot(v_a, v_U),
               gamma = atan2(v_U, v_a); the cross-track velocity is reported, not flown

On the inside of a corner the closest point switches segments on the bisector, where p_x jumps (by
2 d tan(theta/2) at distance d from the corner, theta the turn angle); on the outside it rests on the
corner. Survey legs are straight lines; a polyline leg should turn gently.

Choice: the speed the guidance sees is the one in the leg's vertical plane, so a crab across the leg
does not look like speed along it. The cross-track error is for the lateral loop (not ours) and for
diagnostics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


class LegError(ValueError):
    """An unusable leg description (names the value)."""


@dataclass(frozen=True)
class LegState:
    p_x: float             # m along the leg
    h: float               # m above the vertical datum
    V_T: float             # m/s in the leg's vertical plane
    gamma: float           # rad
    cross_track_m: float   # m, positive left of the direction of travel
    cross_speed_mps: float  # m/s, positive to the left
    segment: int           # index of the segment of the closest point

    @property
    def x(self) -> np.ndarray:
        """The guidance state [p_x, h, V_T, gamma]."""
        return np.array([self.p_x, self.h, self.V_T, self.gamma])


def yaw_quaternion(yaw: float) -> np.ndarray:
    """[x, y, z, w] of a rotation by yaw (rad) about the map's z (up) axis."""
    return np.array([0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)])


def rotate(q, v) -> np.ndarray:
    """v rotated by the unit quaternion q = [x, y, z, w] (body to map: v_map = q v_body q*)."""
    x, y, z, w = (float(c) for c in q)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or norm < 1e-9:
        raise LegError(f"orientation quaternion {[x, y, z, w]} is not a rotation (norm {norm})")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    u = np.array([x, y, z])
    v = np.asarray(v, dtype=float)
    # v' = v + 2 w (u x v) + 2 u x (u x v)
    c = np.cross(u, v)
    return v + 2.0 * w * c + 2.0 * np.cross(u, c)


class Leg:
    """A horizontal polyline in the map frame and the projection of module docstring."""

    def __init__(self, vertices_en, origin_altitude_m: float = 0.0, name: str = "leg",
                 path_length_m: float | None = None):
        P = np.asarray(vertices_en, dtype=float)
        if P.ndim != 2 or P.shape[1] != 2 or P.shape[0] < 2:
            raise LegError(f"{name}: needs >= 2 vertices (E, N) in metres, got shape {P.shape}")
        if not np.all(np.isfinite(P)):
            raise LegError(f"{name}: vertices must be finite, got {P.tolist()}")
        if not math.isfinite(origin_altitude_m):
            raise LegError(f"{name}: origin altitude must be finite, got {origin_altitude_m}")
        d = np.diff(P, axis=0)
        lengths = np.hypot(d[:, 0], d[:, 1])
        short = np.flatnonzero(lengths < 1e-6)
        if short.size:
            raise LegError(f"{name}: segment {int(short[0])} from {P[short[0]].tolist()} has zero length")
        self.name = name
        self.P = P
        self.lengths = lengths
        self.s = np.concatenate([[0.0], np.cumsum(lengths)])
        self.t = d / lengths[:, None]
        self.n = np.column_stack([-self.t[:, 1], self.t[:, 0]])
        self.h_0 = float(origin_altitude_m)
        if path_length_m is not None and not (math.isfinite(path_length_m) and path_length_m > 0):
            raise LegError(f"{name}: path length must be finite and > 0, got {path_length_m}")
        self.kappa = 1.0 if path_length_m is None else float(path_length_m) / float(self.s[-1])
        if abs(self.kappa - 1.0) > 0.05:
            raise LegError(f"{name}: the path is {path_length_m:.1f} m long but its map-frame leg "
                           f"{self.s[-1]:.1f} m: not the same path")

    @property
    def length_m(self) -> float:
        """L: the length p_x runs over (the fitted path's when given)."""
        return float(self.s[-1]) * self.kappa

    def _segment(self, p_x: float) -> int:
        return int(np.clip(np.searchsorted(self.s, p_x / self.kappa, side="right") - 1, 0, len(self.lengths) - 1))

    def point_at(self, p_x: float) -> np.ndarray:
        """(E, N) of the leg at along-leg distance p_x (continued beyond the ends)."""
        i = self._segment(p_x)
        return self.P[i] + (p_x / self.kappa - self.s[i]) * self.t[i]

    def heading_at(self, p_x: float) -> float:
        """Yaw of the leg's direction at p_x (rad, ENU: 0 = east, counter-clockwise)."""
        t = self.t[self._segment(p_x)]
        return math.atan2(float(t[1]), float(t[0]))

    def map_state(self, x, cross_track_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Inverse of `project` for a vehicle on the leg's vertical plane offset by e_y:
        x = [p_x, h, V_T, gamma] -> (r, v) in the map frame."""
        p_x, h, V_T, gamma = (float(v) for v in x)
        i = self._segment(p_x)
        en = self.point_at(p_x) + cross_track_m * self.n[i]
        r = np.array([en[0], en[1], h - self.h_0])
        v = np.array([*(V_T * math.cos(gamma) * self.t[i]), V_T * math.sin(gamma)])
        return r, v

    def project(self, r, v) -> LegState:
        """LegState of a vehicle at r = (E, N, U) with velocity v = (v_E, v_N, v_U), map frame."""
        r = np.asarray(r, dtype=float).reshape(-1)
        v = np.asarray(v, dtype=float).reshape(-1)
        if r.shape != (3,) or v.shape != (3,) or not (np.all(np.isfinite(r)) and np.all(np.isfinite(v))):
            raise LegError(f"{self.name}: position and velocity must be 3 finite values each, got "
                           f"{r.tolist()} and {v.tolist()}")
        rel = r[None, :2] - self.P[:-1]                       # from each segment's start
        tau = np.einsum("ij,ij->i", rel, self.t)              # along each segment
        lo = np.zeros_like(tau)
        hi = self.lengths.copy()
        lo[0], hi[-1] = -np.inf, np.inf                       # continue before the start / past the end
        tau_c = np.clip(tau, lo, hi)
        closest = self.P[:-1] + tau_c[:, None] * self.t
        dist = np.hypot(*(r[None, :2] - closest).T)
        i = int(np.argmin(dist))                              # first of equals: the earlier segment
        e_y = float(np.dot(r[:2] - closest[i], self.n[i]))
        v_a = float(np.dot(v[:2], self.t[i]))
        return LegState(p_x=float(self.s[i] + tau_c[i]) * self.kappa, h=float(r[2]) + self.h_0,
                        V_T=math.hypot(v_a, float(v[2])), gamma=math.atan2(float(v[2]), v_a),
                        cross_track_m=e_y, cross_speed_mps=float(np.dot(v[:2], self.n[i])), segment=i)


def map_origin(dem, origin_xy=None) -> tuple[float, float, float]:
    """(x0, y0, h_0): the map frame's origin in DEM coordinates and the DEM elevation there (m).
    `origin_xy` None or NaN: the centre of the DEM's extent."""
    xmin, xmax, ymin, ymax = dem.extent
    if origin_xy is None or not all(math.isfinite(float(v)) for v in origin_xy):
        x0, y0 = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)
    else:
        x0, y0 = (float(v) for v in origin_xy)
        if not (xmin <= x0 <= xmax and ymin <= y0 <= ymax):
            raise LegError(f"map origin ({x0}, {y0}) is outside the DEM {dem.source}")
    return x0, y0, float(dem.elevation_at(x0, y0))


def leg_in_map(dem, origin, waypoints, path_length_m: float | None = None, name: str = "path") -> Leg:
    """The path through `waypoints` (DEM coordinates) as a Leg in the map frame about `origin`
    (map_origin's (x0, y0, h_0)): ENU in the DEM's local frame at the origin (dem.LocalFrame)."""
    frame = dem.local_frame(origin[0], origin[1])
    w = np.asarray(waypoints, dtype=float).reshape(-1, 2)
    e, n = frame.forward(w[:, 0], w[:, 1])
    return Leg(np.column_stack([e, n]), origin_altitude_m=origin[2], name=name, path_length_m=path_length_m)
