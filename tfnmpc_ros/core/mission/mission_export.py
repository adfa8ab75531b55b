"""A survey as an autopilot mission: waypoints along each leg whose straight segments stay within a stated
tolerance of an altitude profile, written as a QGroundControl `.plan` (JSON) and as a MAVLink waypoint file
(the plain-text `QGC WPL 110` format ground stations read).

Math names:
  s_k, z_k     the profile along a leg: along-leg distance (m) and altitude in the mission's frame (m):
               above mean sea level (EGM96, MAVLink's AMSL) or above the terrain (the DEM's elevation below)
  I            the indices of the profile points kept as waypoints (the first and the last always)
  z_hat(s)     the altitude an autopilot flies between two waypoints: linear in s (a straight segment;
               above the terrain, linear in the height above the DEM, which the autopilot adds to its
               terrain database, taken to be this DEM)
  e = max_k |z_hat(s_k) - z_k|  the largest deviation of the flown segments from the profile

`keep_within` chooses I greedily: from each waypoint, the farthest profile point such that the segment to it
stays within the tolerance of every profile point in between; so e <= tol and every waypoint lies on the
profile.

Mission items (MAVLink's MISSION_ITEM fields): item 0 is home (the first leg's start on the ground,
AMSL), item 1 a DO_CHANGE_SPEED to the survey speed (airspeed), then a NAV_WAYPOINT per kept point of
every leg, in the legs' order (the autopilot flies straight from the end of one leg to the start of the
next: those transits are reported with their clearance). Frames: MAV_FRAME_GLOBAL (0, AMSL) or
MAV_FRAME_GLOBAL_TERRAIN_ALT (10).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

FRAMES = {"amsl": 0, "terrain": 10}     # MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_TERRAIN_ALT
QGC_ALTITUDE_MODE = {"amsl": 1, "terrain": 3}  # QGroundControl: absolute, terrain frame
NAV_WAYPOINT, DO_CHANGE_SPEED, MISSION_FRAME = 16, 178, 2
MAV_TYPE_VTOL_TILTROTOR = 21
WPL_HEADER = "QGC WPL 110"


def keep_within(s, z, tol_m: float) -> np.ndarray:
    """Indices I of module docstring (increasing, first and last included)."""
    s, z = np.asarray(s, float), np.asarray(z, float)
    if s.size < 2 or np.any(np.diff(s) <= 0) or not (np.all(np.isfinite(s)) and np.all(np.isfinite(z))):
        raise ValueError("a profile needs >= 2 finite points at increasing distances")
    if not tol_m > 0:
        raise ValueError(f"the tolerance must be > 0, got {tol_m}")
    keep, i, n = [0], 0, s.size
    while i < n - 1:
        j = i + 1
        while j + 1 < n and deviation(s[i:j + 2], z[i:j + 2]) <= tol_m:
            j += 1
        keep.append(j)
        i = j
    return np.array(keep)


def deviation(s, z) -> float:
    """Largest |straight segment from the first to the last point - z| over the points in between."""
    line = z[0] + (z[-1] - z[0]) * (s - s[0]) / (s[-1] - s[0])
    return float(np.max(np.abs(line - z)))


def flown_deviation(s, z, keep) -> float:
    """e of module docstring for the waypoints `keep`."""
    return float(np.max(np.abs(np.interp(s, s[keep], z[keep]) - z)))


@dataclass(frozen=True)
class MissionItem:
    seq: int
    frame: int
    command: int
    params: tuple          # param1 .. param4
    lat: float
    lon: float
    alt: float
    current: int = 0
    autocontinue: int = 1


def mission_items(home, speed_mps: float, legs, frame: str) -> list[MissionItem]:
    """home = (lat, lon, AMSL altitude); legs = [(lat, lon, alt) arrays of each leg's waypoints] in `frame`."""
    items = [MissionItem(0, FRAMES["amsl"], NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0), *home, current=1),
             MissionItem(1, MISSION_FRAME, DO_CHANGE_SPEED, (0.0, float(speed_mps), -1.0, 0.0), 0.0, 0.0, 0.0)]
    for lat, lon, alt in legs:
        for a, b, c in zip(lat, lon, alt):
            items.append(MissionItem(len(items), FRAMES[frame], NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0),
                                     float(a), float(b), float(c)))
    return items


def wpl_text(items) -> str:
    """The QGC WPL 110 file: a header, then one tab-separated line per item."""
    lines = [WPL_HEADER]
    for it in items:
        fields = [it.seq, it.current, it.frame, it.command, *it.params, f"{it.lat:.8f}", f"{it.lon:.8f}",
                  f"{it.alt:.3f}", it.autocontinue]
        lines.append("\t".join(str(f) for f in fields))
    return "\n".join(lines) + "\n"


def plan_document(items, frame: str, speed_mps: float) -> dict:
    """The QGroundControl .plan of `items` (item 0 is the planned home position)."""
    home, rest = items[0], items[1:]
    out = []
    for it in rest:
        entry = {"type": "SimpleItem", "autoContinue": bool(it.autocontinue), "command": it.command,
                 "doJumpId": it.seq, "frame": it.frame, "params": [*it.params, it.lat, it.lon, it.alt]}
        if it.command == NAV_WAYPOINT:
            entry.update(Altitude=it.alt, AltitudeMode=QGC_ALTITUDE_MODE[frame], AMSLAltAboveTerrain=None)
        out.append(entry)
    return {"fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
            "geoFence": {"circles": [], "polygons": [], "version": 2},
            "rallyPoints": {"points": [], "version": 2},
            "mission": {"version": 2, "firmwareType": 0, "vehicleType": MAV_TYPE_VTOL_TILTROTOR,
                        "cruiseSpeed": float(speed_mps), "hoverSpeed": 5.0,
                        "globalPlanAltitudeMode": QGC_ALTITUDE_MODE[frame],
                        "plannedHomePosition": [home.lat, home.lon, home.alt], "items": out}}


def plan_text(items, frame: str, speed_mps: float) -> str:
    return json.dumps(plan_document(items, frame, speed_mps), indent=2) + "\n"


# The fields of a .plan this export writes and QGroundControl reads (a JSON schema; tests check it).
PLAN_SCHEMA = {
    "type": "object",
    "required": ["fileType", "groundStation", "version", "mission", "geoFence", "rallyPoints"],
    "properties": {
        "fileType": {"const": "Plan"}, "version": {"const": 1}, "groundStation": {"type": "string"},
        "geoFence": {"type": "object", "required": ["version"]},
        "rallyPoints": {"type": "object", "required": ["points", "version"]},
        "mission": {
            "type": "object",
            "required": ["version", "firmwareType", "vehicleType", "cruiseSpeed", "hoverSpeed",
                         "plannedHomePosition", "items"],
            "properties": {
                "version": {"const": 2}, "firmwareType": {"type": "integer"}, "vehicleType": {"type": "integer"},
                "cruiseSpeed": {"type": "number", "exclusiveMinimum": 0}, "hoverSpeed": {"type": "number"},
                "plannedHomePosition": {"type": "array", "minItems": 3, "maxItems": 3,
                                        "items": {"type": "number"}},
                "items": {"type": "array", "minItems": 1, "items": {
                    "type": "object", "required": ["type", "autoContinue", "command", "doJumpId", "frame", "params"],
                    "properties": {
                        "type": {"const": "SimpleItem"}, "autoContinue": {"type": "boolean"},
                        "command": {"type": "integer", "minimum": 0}, "doJumpId": {"type": "integer", "minimum": 1},
                        "frame": {"enum": [0, 2, 3, 10]},
                        "params": {"type": "array", "minItems": 7, "maxItems": 7,
                                   "items": {"type": ["number", "null"]}},
                        "AltitudeMode": {"enum": [0, 1, 2, 3]}}}}}}},
}
