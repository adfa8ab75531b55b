"""A flight for a GIS: the area, the planned legs, the flown track, the turns and the coverage gaps as
GeoJSON, KML and GPX.

All three files hold lon/lat in WGS 84 degrees (DEM coordinates are reprojected with pyproj,
area_file.to_lonlat). Heights go out above the EGM96 geoid, the datum KML and GPX viewers take for
absolute heights, converted from the vehicle's vertical datum by core/terrain/datum.egm96_heights; with
an undeclared (or unconvertible) datum there are none, and the files say so.

* GeoJSON (RFC 7946): a FeatureCollection; `kind` = area (a polygon of the survey area), leg (the
  planned line, lead-in included, with `surveyed_from_m`), track (the flown track in pieces of about
  SEGMENT_M, with `clearance_error_m`: altitude above the DEM minus h_c, and `altitude_m` in
  `vertical_datum`), turn (the planned turn) or gap (a part of the area not covered by valid sensor data).
  Coordinates are 2-D: RFC 7946 heights would have to be ellipsoidal.
* KML: the document named as given (a file name, no folders), its description the coverage note;
  folders "Survey area", "Planned legs" and "Turns" clamped to the ground, "Flown track" (pieces
  coloured by |clearance error|, COLOUR_BANDS_M) at the altitude flown (altitudeMode absolute, EGM96
  heights) and "Coverage gaps" (filled polygons).
* GPX (written with gpxpy): a route per planned leg, a track "flown" with a segment per leg and a
  track "turns"; a track point's <ele> is the vehicle's EGM96 height (GPX's usual "mean sea level"),
  absent when the datum is not known, and its <time> the time it was flown (UTC) when known.
"""

from __future__ import annotations

import datetime
import json
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..terrain.datum import egm96_heights
from ..terrain.dem import Dem
from .area_file import to_lonlat

__all__ = ["FlightGeometry", "TrackPiece", "write_flight_files", "SEGMENT_M", "COLOUR_BANDS_M", "kml_polygons"]

SEGMENT_M = 10.0
# |clearance error| bands (m) and their KML colours (aabbggrr): green, yellow, orange, red.
COLOUR_BANDS_M = (1.0, 2.0, 5.0)
_COLOURS = ("ff00c000", "ff00ffff", "ff0080ff", "ff0000ff")
KML_NS = "http://www.opengis.net/kml/2.2"
_FOLDERS = {"area": "Survey area", "leg": "Planned legs", "track": "Flown track", "turn": "Turns",
            "gap": "Coverage gaps"}


@dataclass(frozen=True)
class TrackPiece:
    """The flown track of one leg: DEM coordinates, clearance error and altitude at each sample."""

    leg: int
    points: np.ndarray        # (K, 2) DEM coordinates
    clearance_error_m: np.ndarray  # (K,)
    altitude_m: np.ndarray    # (K,)
    time_utc_s: np.ndarray | None = None  # (K,) POSIX seconds (UTC) when known


@dataclass(frozen=True)
class FlightGeometry:
    """What `write_flight_files` writes, in DEM coordinates."""

    legs: list                                   # (2+, 2) arrays: each planned leg's line
    surveyed_from_m: list = field(default_factory=list)  # per leg, the lead-in length
    track: list = field(default_factory=list)    # TrackPiece per flown leg
    turns: list = field(default_factory=list)    # (K, 2) arrays
    vertical_datum: str = ""                     # datum of altitude_m ('' undeclared)
    name: str = "survey"                         # the document's name (a file name, no folders)
    area: list = field(default_factory=list)     # (K, 2) rings of the survey area
    gaps: list = field(default_factory=list)     # (K, 2) rings of the coverage gaps
    description: str = ""                        # e.g. the coverage note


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


def _polygon_feature(kind: str, f, ring, props: dict) -> dict:
    coords = _lonlat_list(f, ring)
    return {"type": "Feature", "properties": dict(props, kind=kind),
            "geometry": {"type": "Polygon", "coordinates": [coords + coords[:1]]}}


def _features(geom: FlightGeometry, dem: Dem) -> list[dict]:
    f = to_lonlat(dem)
    frame = dem.local_frame()
    out = [_polygon_feature("area", f, ring, {"part": i + 1}) for i, ring in enumerate(geom.area)]
    for k, leg in enumerate(geom.legs):
        props = {"kind": "leg", "leg": k + 1}
        if k < len(geom.surveyed_from_m):
            props["surveyed_from_m"] = float(geom.surveyed_from_m[k])
        out.append({"type": "Feature", "properties": props,
                    "geometry": {"type": "LineString", "coordinates": _lonlat_list(f, leg)}})
    for piece in geom.track:
        ll = _lonlat_list(f, piece.points)
        lon, lat = np.array(ll).T
        msl = egm96_heights(piece.altitude_m, lat, lon, geom.vertical_datum)
        for sl, err in _pieces(piece, frame.forward(piece.points[:, 0], piece.points[:, 1])):
            props = {"kind": "track", "leg": piece.leg + 1, "clearance_error_m": round(err, 3),
                     "altitude_m": round(float(np.mean(piece.altitude_m[sl])), 3),
                     "vertical_datum": geom.vertical_datum or "undeclared"}
            feature = {"type": "Feature", "geometry": {"type": "LineString", "coordinates": ll[sl]},
                       "properties": props}
            if msl is not None:  # for the KML's absolute altitudes (not written to the GeoJSON)
                feature["_egm96_m"] = [round(float(v), 2) for v in msl[sl]]
            out.append(feature)
    for k, turn in enumerate(geom.turns):
        out.append({"type": "Feature", "properties": {"kind": "turn", "after_leg": k + 1},
                    "geometry": {"type": "LineString", "coordinates": _lonlat_list(f, turn)}})
    out += [_polygon_feature("gap", f, ring, {"gap": i + 1}) for i, ring in enumerate(geom.gaps)]
    return out


def _band(err: float) -> int:
    return int(np.searchsorted(COLOUR_BANDS_M, abs(err), side="left"))


def _q(tag: str) -> str:
    return f"{{{KML_NS}}}{tag}"


def _kml_styles(doc) -> None:
    styles = {"leg": ("ffff8000", 2, None), "turn": ("ffa0a0a0", 2, None), "area": ("ff000000", 2, "00000000"),
              "gap": ("ff0000ff", 1, "800000ff")}
    styles.update({f"track{b}": (c, 4, None) for b, c in enumerate(_COLOURS)})
    for sid, (colour, width, fill) in styles.items():
        style = ET.SubElement(doc, _q("Style"), id=sid)
        line = ET.SubElement(style, _q("LineStyle"))
        ET.SubElement(line, _q("color")).text = colour
        ET.SubElement(line, _q("width")).text = str(width)
        if fill is not None:
            ET.SubElement(ET.SubElement(style, _q("PolyStyle")), _q("color")).text = fill


def _folder_notes(absolute: bool) -> dict:
    bands = ", ".join(f"{c}: |error| < {b} m" for c, b in zip(("green", "yellow", "orange"), COLOUR_BANDS_M))
    height = ("at the altitude flown, EGM96 heights (absolute)" if absolute
              else "clamped to the ground: the altitude's vertical datum is not known")
    return {"track": f"clearance error colours: {bands}, red above; {height}",
            "gap": "parts of the survey area not covered by valid sensor data"}


def kml_polygons(parent, rings_lonlat, style: str, names) -> None:
    """Placemarks of filled polygons (lon/lat rings) into a KML Folder or Document element."""
    for ring, name in zip(rings_lonlat, names):
        pm = ET.SubElement(parent, _q("Placemark"))
        ET.SubElement(pm, _q("name")).text = name
        ET.SubElement(pm, _q("styleUrl")).text = f"#{style}"
        outer = ET.SubElement(ET.SubElement(ET.SubElement(pm, _q("Polygon")), _q("outerBoundaryIs")),
                              _q("LinearRing"))
        ET.SubElement(outer, _q("coordinates")).text = " ".join(f"{x},{y}" for x, y in ring)


def _kml_line(pm, coords, altitudes=None) -> None:
    ls = ET.SubElement(pm, _q("LineString"))
    if altitudes is None:
        ET.SubElement(ls, _q("tessellate")).text = "1"
        ET.SubElement(ls, _q("altitudeMode")).text = "clampToGround"
        ET.SubElement(ls, _q("coordinates")).text = " ".join(f"{x},{y}" for x, y in coords)
    else:
        ET.SubElement(ls, _q("altitudeMode")).text = "absolute"
        ET.SubElement(ls, _q("coordinates")).text = " ".join(f"{x},{y},{z}" for (x, y), z in zip(coords, altitudes))


def _kml(features: list[dict], geom: FlightGeometry) -> ET.ElementTree:
    ET.register_namespace("", KML_NS)
    root = ET.Element(_q("kml"))
    doc = ET.SubElement(root, _q("Document"))
    ET.SubElement(doc, _q("name")).text = geom.name
    if geom.description:
        ET.SubElement(doc, _q("description")).text = geom.description
    _kml_styles(doc)
    notes = _folder_notes(any("_egm96_m" in f for f in features))
    made = {}
    for feat in features:
        kind, props = feat["properties"]["kind"], feat["properties"]
        if kind not in made:
            made[kind] = ET.SubElement(doc, _q("Folder"))
            ET.SubElement(made[kind], _q("name")).text = _FOLDERS[kind]
            if kind in notes:
                ET.SubElement(made[kind], _q("description")).text = notes[kind]
        if kind in ("area", "gap"):
            label = f"area part {props['part']}" if kind == "area" else f"gap {props['gap']}"
            kml_polygons(made[kind], [feat["geometry"]["coordinates"][0]], kind, [label])
            continue
        pm = ET.SubElement(made[kind], _q("Placemark"))
        if kind == "track":
            ET.SubElement(pm, _q("name")).text = f"leg {props['leg']}: {props['clearance_error_m']:+.2f} m"
            style = f"track{_band(props['clearance_error_m'])}"
            data = ET.SubElement(pm, _q("ExtendedData"))
            for key in ("leg", "clearance_error_m", "altitude_m", "vertical_datum"):
                d = ET.SubElement(data, _q("Data"), name=key)
                ET.SubElement(d, _q("value")).text = str(props[key])
        else:
            label = f"leg {props['leg']}" if kind == "leg" else f"turn after leg {props['after_leg']}"
            ET.SubElement(pm, _q("name")).text = label
            style = kind
        ET.SubElement(pm, _q("styleUrl")).text = f"#{style}"
        _kml_line(pm, feat["geometry"]["coordinates"], feat.get("_egm96_m"))
    ET.indent(root)
    return ET.ElementTree(root)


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
        lon, lat = (np.ravel(v) for v in f(piece.points[:, 0], piece.points[:, 1]))
        ele = egm96_heights(piece.altitude_m, lat, lon, geom.vertical_datum)
        times = piece.time_utc_s
        seg = gpxpy.gpx.GPXTrackSegment()
        seg.points = [gpxpy.gpx.GPXTrackPoint(
            latitude=float(b), longitude=float(a), elevation=None if ele is None else round(float(ele[i]), 2),
            time=None if times is None else datetime.datetime.fromtimestamp(float(times[i]), datetime.timezone.utc))
            for i, (a, b) in enumerate(zip(lon, lat))]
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
    plain = [{k: v for k, v in feat.items() if not k.startswith("_")} for feat in features]
    paths[0].write_text(json.dumps({"type": "FeatureCollection", "name": geom.name, "features": plain}) + "\n")
    _kml(features, geom).write(paths[1], encoding="UTF-8", xml_declaration=True)
    paths[2].write_text(_gpx(geom, dem))
    return paths
