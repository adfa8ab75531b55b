"""A flight for a GIS: the planned legs, the flown track and the turns as GeoJSON, KML and GPX.

All three files hold lon/lat in WGS 84 degrees (DEM coordinates are reprojected with pyproj,
area_file.to_lonlat).

* GeoJSON (RFC 7946): a FeatureCollection; `kind` = leg (the planned line, lead-in included, with
  `surveyed_from_m`), track (the flown track in pieces of about SEGMENT_M, with `clearance_error_m`:
  altitude above the DEM minus h_c, and `altitude_m` in `vertical_datum`) or turn (the planned turn).
  Coordinates are 2-D: RFC 7946 heights would have to be ellipsoidal.
* KML: folders "Planned legs", "Flown track" (pieces coloured by |clearance error|, COLOUR_BANDS_M)
  and "Turns", lines clamped to the ground (no altitude datum to get wrong in the viewer).
* GPX (written with gpxpy): a route per planned leg, a track "flown" with a segment per leg and a
  track "turns"; a track point's <ele> is the vehicle's altitude above the EGM96 geoid (GPX's usual
  "mean sea level") when the altitude datum is known, and absent otherwise.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..terrain.dem import Dem
from .area_file import to_lonlat

__all__ = ["FlightGeometry", "TrackPiece", "write_flight_files", "SEGMENT_M", "COLOUR_BANDS_M"]

SEGMENT_M = 10.0
# |clearance error| bands (m) and their KML colours (aabbggrr): green, yellow, orange, red.
COLOUR_BANDS_M = (1.0, 2.0, 5.0)
_COLOURS = ("ff00c000", "ff00ffff", "ff0080ff", "ff0000ff")
KML_NS = "http://www.opengis.net/kml/2.2"


@dataclass(frozen=True)
class TrackPiece:
    """The flown track of one leg: DEM coordinates, clearance error and altitude at each sample."""

    leg: int
    points: np.ndarray        # (K, 2) DEM coordinates
    clearance_error_m: np.ndarray  # (K,)
    altitude_m: np.ndarray    # (K,)


@dataclass(frozen=True)
class FlightGeometry:
    """What `write_flight_files` writes, in DEM coordinates."""

    legs: list                                   # (2+, 2) arrays: each planned leg's line
    surveyed_from_m: list = field(default_factory=list)  # per leg, the lead-in length
    track: list = field(default_factory=list)    # TrackPiece per flown leg
    turns: list = field(default_factory=list)    # (K, 2) arrays
    vertical_datum: str = ""                     # datum of altitude_m ('' undeclared)
    name: str = "survey"


def _pieces(piece: TrackPiece, east_north) -> list[tuple[slice, float]]:
    """Consecutive index ranges of about SEGMENT_M along the track, with their mean clearance error."""
    e, n = east_north
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(e), np.diff(n)))])
    cuts = [0]
    for i in range(1, len(s)):
        if s[i] - s[cuts[-1]] >= SEGMENT_M or i == len(s) - 1:
            cuts.append(i)
    return [(slice(a, b + 1), float(np.mean(piece.clearance_error_m[a:b + 1]))) for a, b in zip(cuts, cuts[1:])]


def _lonlat_list(f, xy) -> list[list[float]]:
    lon, lat = f(np.asarray(xy)[:, 0], np.asarray(xy)[:, 1])
    return [[round(float(a), 8), round(float(b), 8)] for a, b in zip(np.ravel(lon), np.ravel(lat))]


def _features(geom: FlightGeometry, dem: Dem) -> list[dict]:
    f = to_lonlat(dem)
    frame = dem.local_frame()
    out = []
    for k, leg in enumerate(geom.legs):
        props = {"kind": "leg", "leg": k + 1}
        if k < len(geom.surveyed_from_m):
            props["surveyed_from_m"] = float(geom.surveyed_from_m[k])
        out.append({"type": "Feature", "properties": props,
                    "geometry": {"type": "LineString", "coordinates": _lonlat_list(f, leg)}})
    for piece in geom.track:
        ll = _lonlat_list(f, piece.points)
        for sl, err in _pieces(piece, frame.forward(piece.points[:, 0], piece.points[:, 1])):
            out.append({"type": "Feature", "geometry": {"type": "LineString", "coordinates": ll[sl]},
                        "properties": {"kind": "track", "leg": piece.leg + 1, "clearance_error_m": round(err, 3),
                                       "altitude_m": round(float(np.mean(piece.altitude_m[sl])), 3),
                                       "vertical_datum": geom.vertical_datum or "undeclared"}})
    for k, turn in enumerate(geom.turns):
        out.append({"type": "Feature", "properties": {"kind": "turn", "after_leg": k + 1},
                    "geometry": {"type": "LineString", "coordinates": _lonlat_list(f, turn)}})
    return out


def _band(err: float) -> int:
    return int(np.searchsorted(COLOUR_BANDS_M, abs(err), side="left"))


def _kml(features: list[dict], name: str) -> ET.ElementTree:
    ET.register_namespace("", KML_NS)
    q = lambda tag: f"{{{KML_NS}}}{tag}"  # noqa: E731
    root = ET.Element(q("kml"))
    doc = ET.SubElement(root, q("Document"))
    ET.SubElement(doc, q("name")).text = name
    styles = {"leg": ("ffff8000", 2), "turn": ("ffa0a0a0", 2)}
    styles.update({f"track{b}": (c, 4) for b, c in enumerate(_COLOURS)})
    for sid, (colour, width) in styles.items():
        line = ET.SubElement(ET.SubElement(doc, q("Style"), id=sid), q("LineStyle"))
        ET.SubElement(line, q("color")).text = colour
        ET.SubElement(line, q("width")).text = str(width)
    bands = ", ".join(f"{c}: |error| < {b} m" for c, b in zip(("green", "yellow", "orange"), COLOUR_BANDS_M))
    folders = {"leg": ("Planned legs", ""), "track": ("Flown track", f"clearance error colours: {bands}, red above"),
               "turn": ("Turns", "")}
    made = {}
    for feat in features:
        kind, props = feat["properties"]["kind"], feat["properties"]
        if kind not in made:
            made[kind] = ET.SubElement(doc, q("Folder"))
            ET.SubElement(made[kind], q("name")).text = folders[kind][0]
            if folders[kind][1]:
                ET.SubElement(made[kind], q("description")).text = folders[kind][1]
        pm = ET.SubElement(made[kind], q("Placemark"))
        if kind == "track":
            ET.SubElement(pm, q("name")).text = f"leg {props['leg']}: {props['clearance_error_m']:+.2f} m"
            style = f"track{_band(props['clearance_error_m'])}"
            data = ET.SubElement(pm, q("ExtendedData"))
            for key in ("leg", "clearance_error_m", "altitude_m", "vertical_datum"):
                d = ET.SubElement(data, q("Data"), name=key)
                ET.SubElement(d, q("value")).text = str(props[key])
        else:
            label = f"leg {props['leg']}" if kind == "leg" else f"turn after leg {props['after_leg']}"
            ET.SubElement(pm, q("name")).text = label
            style = kind
        ET.SubElement(pm, q("styleUrl")).text = f"#{style}"
        ls = ET.SubElement(pm, q("LineString"))
        ET.SubElement(ls, q("tessellate")).text = "1"
        ET.SubElement(ls, q("altitudeMode")).text = "clampToGround"
        ET.SubElement(ls, q("coordinates")).text = " ".join(f"{x},{y}" for x, y in feat["geometry"]["coordinates"])
    ET.indent(root)
    return ET.ElementTree(root)


def _msl_m(altitude_m, lat, lon, datum: str):
    """Altitude above the EGM96 geoid, or None when the datum is not one we can convert."""
    from ..terrain.geoid import egm96_height_m

    if datum == "egm96":
        return np.asarray(altitude_m, float)
    if datum == "ellipsoid":
        return np.asarray(altitude_m, float) - egm96_height_m(lat, lon)
    return None


def _gpx(geom: FlightGeometry, dem: Dem) -> str:
    import gpxpy.gpx

    f = to_lonlat(dem)
    gpx = gpxpy.gpx.GPX()
    gpx.name, gpx.creator = geom.name, "tfnmpc_ros"
    for k, leg in enumerate(geom.legs):
        route = gpxpy.gpx.GPXRoute(name=f"leg {k + 1}")
        route.points = [gpxpy.gpx.GPXRoutePoint(latitude=lat, longitude=lon) for lon, lat in _lonlat_list(f, leg)]
        gpx.routes.append(route)
    flown = gpxpy.gpx.GPXTrack(name="flown", description="vehicle track; ele: altitude above the EGM96 geoid")
    for piece in geom.track:
        lon, lat = f(piece.points[:, 0], piece.points[:, 1])
        ele = _msl_m(piece.altitude_m, lat, lon, geom.vertical_datum)
        seg = gpxpy.gpx.GPXTrackSegment()
        seg.points = [gpxpy.gpx.GPXTrackPoint(latitude=float(b), longitude=float(a),
                                              elevation=None if ele is None else round(float(ele[i]), 2))
                      for i, (a, b) in enumerate(zip(np.ravel(lon), np.ravel(lat)))]
        flown.segments.append(seg)
    if geom.track:
        gpx.tracks.append(flown)
    if geom.turns:
        turns = gpxpy.gpx.GPXTrack(name="turns")
        for turn in geom.turns:
            seg = gpxpy.gpx.GPXTrackSegment()
            seg.points = [gpxpy.gpx.GPXTrackPoint(latitude=lat, longitude=lon) for lon, lat in _lonlat_list(f, turn)]
            turns.segments.append(seg)
        gpx.tracks.append(turns)
    return gpx.to_xml(version="1.1")


def write_flight_files(out_dir, stem: str, geom: FlightGeometry, dem: Dem) -> list[Path]:
    """<stem>.geojson, <stem>.kml and <stem>.gpx in out_dir (module docstring); their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    features = _features(geom, dem)
    paths = [out_dir / f"{stem}.{ext}" for ext in ("geojson", "kml", "gpx")]
    paths[0].write_text(json.dumps({"type": "FeatureCollection", "name": geom.name, "features": features}) + "\n")
    _kml(features, geom.name).write(paths[1], encoding="UTF-8", xml_declaration=True)
    paths[2].write_text(_gpx(geom, dem))
    return paths
