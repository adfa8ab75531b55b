"""Survey of an area: its description, validation, and the lawnmower legs over it.

Math names (all horizontal, metres, in the local ENU frame of the DEM about the area's centre,
dem.LocalFrame):
  A            the area: a simple polygon (no self-intersection), vertices A_j in either order
  psi          line heading: direction of the legs, degrees clockwise from north (0 = north, 90 = east)
  t, n         unit vector along the legs [sin psi, cos psi] and across them [cos psi, -sin psi]
  u, w         coordinates along (t) and across (n) the legs: u = r . t, w = r . n
  d            line spacing; leg k lies on w_k = w_min + d/2 + k d (w_min, w_max the area's extent in w)
  legs         the intervals of each line w_k inside A (a concave area can give several per line),
               flown in order of k, alternating direction (boustrophedon)

A survey YAML document (`load_survey`) has one mapping `survey:` with
  area:             {polygon: [[x, y], ...]} or {rectangle: {center: [x, y], width_m, length_m}}
                    (a rectangle's length lies along the line heading), or instead
  area_file:        a GeoJSON, KML or GeoPackage file holding the polygon, in any CRS it declares
                    (core/mission/area_file.py; relative to the YAML's folder), with optional
                    layer: and feature: (name or 0-based index) to pick one of several polygons
  coordinates:      dem (the DEM's CRS, default) or lonlat; lonlat needs a geographic DEM
  line_heading_deg, line_spacing_m, clearance_m, min_clearance_m, speed_mps
  turn:             climb_and_hold (the only transition: climb to the next leg's entry height, hold)
  lead_in_m:        straight run before each leg's first surveyed metre (default 100), so the
                    guidance is settled when the sensor's stretch begins; the shortest one: with
                    size_lead_in (default true) `tfnmpc survey` lengthens it leg by leg, up to
                    max_lead_in_m (default 800), until the whole-path optimum on the model flown is within
                    the tolerance at the area's edge (core/mission/lead_in.py)
  lead_out_m:       straight run past each leg's last surveyed metre (default 50): the fitted cosine
                    series is flat at the ends of its path (every term's slope is 0 there), so the
                    reference leaves the terrain over the path's last tens of metres; the lead-out puts
                    that outside the area
  swath_m:          the sensor's swath, the width across the track it sees (default 150)
  height_tolerance_m, pitch_band_deg:  the sensor's data are valid where its height above the ground is
                    within height_tolerance_m of h_c (default 2) and the pitch within pitch_band_deg of
                    the held attitude (default 2; core/mission/coverage.py)
  min_coverage:     the share of the area that must be covered by valid data for the survey to pass
                    (default 0.95)
  parent_coverage:  a re-fly's: the coverage raster (GeoTIFF) of the survey whose gaps it flies; the
                    report adds the re-fly to it (relative to the YAML's folder)
Every error names the file and the field.

Lines and legs with a swath S (core/mission/swath.py): enough lines that the outermost lie at most
S / 2 inside the area's edges, and each leg's surveyed stretch grown (or a leg added) until the swaths
cover the area, as far as the bands of the lines reach.

An area of several parts (`area_parts`, from a multi-polygon, e.g. the gaps of a re-fly): the lines
run over all of them, and `area` is their convex hull (the frame, the DEM check and the line extent).

An area file alone (`survey_for_area`, `tfnmpc survey --survey field.kml`) is surveyed with the
documented defaults: lines along the area's long axis (the long side of its minimum rotated
rectangle: the fewest turns), DEFAULT_LINE_SPACING_M apart, lead-in 100 m, and h_c, h_min and the
speed from the configuration (guidance.clearance_m, guidance.min_clearance_m,
vehicle.nominal_speed_mps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..terrain.dem import Dem, LocalFrame

TURNS = ("climb_and_hold",)
MAX_LEGS = 500
DEFAULT_LINE_SPACING_M = 100.0
DEFAULT_SWATH_M = 150.0
# the survey fields that take a number (load_survey), and those that are true/false
NUMBER_FIELDS = ("line_heading_deg", "line_spacing_m", "clearance_m", "min_clearance_m", "speed_mps", "lead_in_m",
                 "lead_out_m", "swath_m", "height_tolerance_m", "pitch_band_deg", "min_coverage", "max_lead_in_m")
FLAG_FIELDS = ("size_lead_in",)
TEXT_FIELDS = ("parent_coverage",)


class SurveyError(ValueError):
    """An unusable survey description (names the file and field)."""


@dataclass(frozen=True)
class Survey:
    area: np.ndarray                 # (K, 2) polygon in DEM coordinates
    line_heading_deg: float
    line_spacing_m: float
    clearance_m: float = 30.0
    min_clearance_m: float = 10.0
    speed_mps: float = 25.0
    turn: str = "climb_and_hold"
    lead_in_m: float = 100.0
    source: str = "survey"
    swath_m: float = DEFAULT_SWATH_M
    lead_out_m: float = 50.0
    height_tolerance_m: float = 2.0
    pitch_band_deg: float = 2.0
    min_coverage: float = 0.95
    size_lead_in: bool = True
    max_lead_in_m: float = 800.0
    area_parts: tuple = ()           # (K_i, 2) polygons in DEM coordinates; () = `area` alone
    parent_coverage: str = ""        # a re-fly's: the coverage raster of the survey it completes

    @property
    def rings(self) -> list:
        """The area's polygons (DEM coordinates): `area_parts`, or `area` alone."""
        return list(self.area_parts) if self.area_parts else [self.area]

    def __post_init__(self) -> None:
        s = self.source
        A = _vertices(self.area, s, "area")
        parts = tuple(_vertices(p, s, f"area part {i}") for i, p in enumerate(self.area_parts))
        for name, lo in (("line_spacing_m", 0.0), ("clearance_m", 0.0), ("speed_mps", 0.0), ("swath_m", 0.0),
                         ("height_tolerance_m", 0.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > lo):
                raise SurveyError(f"{s}: {name} must be > {lo:g}, got {v!r}")
        if not (isinstance(self.min_coverage, (int, float)) and 0.0 <= self.min_coverage <= 1.0):
            raise SurveyError(f"{s}: min_coverage must be a share in [0, 1], got {self.min_coverage!r}")
        if not isinstance(self.size_lead_in, bool):
            raise SurveyError(f"{s}: size_lead_in must be true or false, got {self.size_lead_in!r}")
        if not self.max_lead_in_m >= self.lead_in_m:
            raise SurveyError(f"{s}: max_lead_in_m ({self.max_lead_in_m!r}) must be >= lead_in_m ({self.lead_in_m})")
        for name in ("min_clearance_m", "lead_in_m", "lead_out_m", "pitch_band_deg"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise SurveyError(f"{s}: {name} must be >= 0, got {v!r}")
        if not math.isfinite(self.line_heading_deg):
            raise SurveyError(f"{s}: line_heading_deg must be finite, got {self.line_heading_deg!r}")
        if self.turn not in TURNS:
            raise SurveyError(f"{s}: turn must be one of {TURNS}, got {self.turn!r}")
        for name, ring in [("area polygon", A)] + [(f"area part {i}", p) for i, p in enumerate(parts)]:
            crossing = _self_intersection(ring)
            if crossing is not None:
                i, j = crossing
                raise SurveyError(f"{s}: {name} intersects itself (edge {i} crosses edge {j})")
        object.__setattr__(self, "area", A)
        object.__setattr__(self, "area_parts", parts)


def _vertices(area, source: str, what: str) -> np.ndarray:
    """The ring's vertices, checked; a vertex repeating the one before it (or the last the first) dropped."""
    A = np.asarray(area, dtype=float)
    if A.ndim == 2 and A.shape[1] == 2 and len(A) > 1 and np.all(np.isfinite(A)):
        keep = np.concatenate([[True], np.any(A[1:] != A[:-1], axis=1)])
        A = A[keep]
        if len(A) > 1 and np.all(A[-1] == A[0]):
            A = A[:-1]
    if A.ndim != 2 or A.shape[1] != 2 or A.shape[0] < 3:
        raise SurveyError(f"{source}: {what} needs >= 3 vertices [x, y], got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise SurveyError(f"{source}: {what} vertices must be finite, got {A.tolist()}")
    return A


@dataclass(frozen=True)
class SurveyLeg:
    index: int
    waypoints: np.ndarray   # (2, 2) start, end in DEM coordinates (lead-in included)
    vertices_m: np.ndarray  # (2, 2) the same in the survey's local ENU frame
    surveyed_from_m: float  # along-leg distance where the surveyed stretch starts (= lead-in)
    length_m: float
    lead_out_m: float = 0.0  # past the surveyed stretch's end

    @property
    def surveyed_m(self) -> float:
        return self.length_m - self.surveyed_from_m - self.lead_out_m


@dataclass(frozen=True)
class SurveyPlan:
    survey: Survey
    frame: LocalFrame
    legs: list = field(default_factory=list)

    @property
    def surveyed_length_m(self) -> float:
        return float(sum(leg.surveyed_m for leg in self.legs))


def climb_and_hold(end_en, start_en, x_end, h_entry_m: float) -> tuple[float, float, np.ndarray]:
    """The `climb_and_hold` turn from a leg's end (E, N) to the next leg's start (E, N), map frame: a
    half circle whose diameter joins them, flown level at the higher of the altitude reached and the
    next leg's entry height h_entry_m (h_t(0) + h_c), at the speed reached (x_end = [p_x, h, V_T, gamma]
    at the end). Returns (gap_m, duration_s, x_0 of the next leg = [0, h_turn, V_T, 0])."""
    gap_m = float(np.linalg.norm(np.asarray(start_en, dtype=float) - np.asarray(end_en, dtype=float)))
    V_T = max(float(x_end[2]), 1.0)
    h_turn = max(float(x_end[1]), float(h_entry_m))
    return gap_m, 0.5 * math.pi * gap_m / V_T, np.array([0.0, h_turn, V_T, 0.0])


def _segments_cross(p1, p2, q1, q2) -> bool:
    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and 0 not in (d1, d2, d3, d4):
        return True

    def on(a, b, c):  # c on segment ab, given collinear
        return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(a[1], b[1])

    return any(d == 0 and on(a, b, c) for d, a, b, c in
               ((d1, q1, q2, p1), (d2, q1, q2, p2), (d3, p1, p2, q1), (d4, p1, p2, q2)))


def _self_intersection(A: np.ndarray):
    """(i, j) of the first two non-adjacent edges that touch or cross, else None (O(K^2))."""
    K = len(A)
    edges = [(A[i], A[(i + 1) % K]) for i in range(K)]
    for i in range(K):
        for j in range(i + 1, K):
            if j == i + 1 or (i == 0 and j == K - 1):
                continue  # neighbours share a vertex
            if _segments_cross(*edges[i], *edges[j]):
                return i, j
    return None


def rectangle(center, width_m: float, length_m: float, heading_deg: float, frame: LocalFrame) -> np.ndarray:
    """Corners (DEM coordinates) of a rectangle whose length runs along heading_deg."""
    psi = math.radians(heading_deg)
    t, n = np.array([math.sin(psi), math.cos(psi)]), np.array([math.cos(psi), -math.sin(psi)])
    ce, cn = frame.forward(center[0], center[1])
    c = np.array([float(ce), float(cn)])
    corners = [c + a * 0.5 * length_m * t + b * 0.5 * width_m * n for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    x, y = frame.inverse(*np.array(corners).T)
    return np.column_stack([x, y])


def lawnmower(survey: Survey, dem: Dem) -> SurveyPlan:
    """The legs of module docstring over `dem`; checks that the area and every leg lie on the DEM."""
    from . import swath

    s = survey.source
    xmin, xmax, ymin, ymax = dem.extent
    for ring in survey.rings:
        outside = np.flatnonzero((ring[:, 0] < xmin) | (ring[:, 0] > xmax) | (ring[:, 1] < ymin) | (ring[:, 1] > ymax))
        if outside.size:
            raise SurveyError(f"{s}: area vertex {int(outside[0])} {ring[outside[0]].tolist()} is outside the DEM "
                              f"{dem.source} ({dem._describe_extent()})")
    cx, cy = survey.area.mean(axis=0)
    frame = dem.local_frame(cx, cy)
    t, n = swath.axes(survey.line_heading_deg)
    rings_uw = []
    for ring in survey.rings:
        P = np.column_stack(frame.forward(ring[:, 0], ring[:, 1]))
        rings_uw.append(np.column_stack([P @ t, P @ n]))
    w_all = np.concatenate([r[:, 1] for r in rings_uw])
    d = survey.line_spacing_m
    lines = swath.line_offsets(w_all.min(), w_all.max(), d, survey.swath_m)
    if lines.size < 1:
        raise SurveyError(f"{s}: the area is {w_all.max() - w_all.min():.1f} m wide across the line heading, less "
                          f"than one line_spacing_m = {d} m: no leg fits")
    if lines.size > MAX_LEGS:
        raise SurveyError(f"{s}: {lines.size} legs at line_spacing_m = {d} m (more than {MAX_LEGS})")
    intervals = [swath._merged([iv for r in rings_uw for iv in _intervals(r[:, 0], r[:, 1], w_k)]) for w_k in lines]
    intervals = swath.cover_ends(rings_uw, lines, intervals, survey.swath_m, d)
    legs = []
    for w_k, line in zip(lines, intervals):
        for a, b in line:
            if len(legs) % 2:
                a, b = b, a  # boustrophedon: every other leg flown back
            legs.append(make_leg(len(legs), a * t + w_k * n, b * t + w_k * n, survey.lead_in_m, frame, dem, s,
                                 survey.lead_out_m))
    if len(legs) > MAX_LEGS:
        raise SurveyError(f"{s}: {len(legs)} legs at line_spacing_m = {d} m (more than {MAX_LEGS})")
    return SurveyPlan(survey=survey, frame=frame, legs=legs)


def make_leg(index: int, surveyed_start_en, end_en, lead_in_m: float, frame: LocalFrame, dem: Dem,
             source: str = "survey", lead_out_m: float = 0.0) -> SurveyLeg:
    """The straight leg whose surveyed stretch runs from surveyed_start_en to end_en (local frame) after a
    lead-in of lead_in_m, and on for lead_out_m; SurveyError when it leaves the DEM."""
    a, b = np.asarray(surveyed_start_en, dtype=float), np.asarray(end_en, dtype=float)
    stretch = float(np.hypot(*(b - a)))
    direction = (b - a) / stretch if stretch > 0 else np.array([1.0, 0.0])
    ends = np.array([a - lead_in_m * direction, b + lead_out_m * direction])
    x, y = frame.inverse(ends[:, 0], ends[:, 1])
    wp = np.column_stack([x, y])
    xmin, xmax, ymin, ymax = dem.extent
    bad = np.flatnonzero((wp[:, 0] < xmin) | (wp[:, 0] > xmax) | (wp[:, 1] < ymin) | (wp[:, 1] > ymax))
    if bad.size:
        raise SurveyError(f"{source}: leg {index} (with lead_in_m = {lead_in_m:g}, lead_out_m = {lead_out_m:g}) "
                          f"leaves the DEM at {wp[bad[0]].tolist()}")
    return SurveyLeg(index=index, waypoints=wp, vertices_m=ends, surveyed_from_m=float(lead_in_m),
                     length_m=stretch + float(lead_in_m) + float(lead_out_m), lead_out_m=float(lead_out_m))


def surveyed_stretch_en(leg: SurveyLeg) -> np.ndarray:
    """(2, 2): the start and end of a leg's surveyed stretch in the survey's local frame."""
    P = np.asarray(leg.vertices_m, dtype=float)
    d = P[1] - P[0]
    t = d / np.hypot(*d)
    return np.array([P[0] + leg.surveyed_from_m * t, P[1] - leg.lead_out_m * t])


def with_lead_in(plan: SurveyPlan, index: int, lead_in_m: float, dem: Dem) -> SurveyLeg:
    """Leg `index` of `plan` with another lead-in (the surveyed stretch unchanged)."""
    a, b = surveyed_stretch_en(plan.legs[index])
    return make_leg(index, a, b, lead_in_m, plan.frame, dem, plan.survey.source, plan.legs[index].lead_out_m)


def _intervals(u: np.ndarray, w: np.ndarray, w_k: float) -> list[tuple[float, float]]:
    """Intervals of the line w = w_k inside the polygon (u, w), as (u_a, u_b) with u_a < u_b."""
    K = len(u)
    hits = []
    for i in range(K):
        j = (i + 1) % K
        if (w[i] > w_k) != (w[j] > w_k):  # half-open rule: a vertex on the line counts once
            hits.append(u[i] + (w_k - w[i]) * (u[j] - u[i]) / (w[j] - w[i]))
    hits.sort()
    return [(hits[m], hits[m + 1]) for m in range(0, len(hits) - 1, 2) if hits[m + 1] - hits[m] > 1e-6]


def load_survey(path, dem: Dem) -> Survey:
    """A Survey from a YAML file (module docstring); `dem` resolves rectangles and lon/lat."""
    from ..params import read_yaml

    path = Path(path)
    doc = read_yaml(path, "the survey", SurveyError)
    if not isinstance(doc, dict) or not isinstance(doc.get("survey"), dict):
        raise SurveyError(f"{path}: needs a mapping 'survey:' at the top")
    s = dict(doc["survey"])
    src = f"{path}: survey"
    known = {"area", "area_file", "layer", "feature", "coordinates", "turn", *NUMBER_FIELDS, *FLAG_FIELDS,
             *TEXT_FIELDS}
    unknown = sorted(set(s) - known)
    if unknown:
        raise SurveyError(f"{src}: unknown field(s) {unknown} (known: {sorted(known)})")
    if "area_file" in s:
        if "area" in s or "coordinates" in s:
            raise SurveyError(f"{src}: give either area (with coordinates) or area_file, not both")
        s["area"] = _area_from_file(path, s.pop("area_file"), s.pop("layer", None), s.pop("feature", None), dem, src)
        s["coordinates"] = "dem"
    elif "layer" in s or "feature" in s:
        raise SurveyError(f"{src}: layer and feature choose a polygon of an area_file; there is none")
    for name in ("area", "line_heading_deg", "line_spacing_m"):
        if name not in s:
            raise SurveyError(f"{src}: field '{name}' is missing")
    coords = s.pop("coordinates", "dem")
    if coords not in ("dem", "lonlat"):
        raise SurveyError(f"{src}.coordinates must be dem or lonlat, got {coords!r}")
    if coords == "lonlat" and not dem.geographic:
        raise SurveyError(f"{src}.coordinates = lonlat needs a geographic DEM; {dem.source} is projected "
                          f"({dem.crs}): give the area in the DEM's CRS")
    area = s.pop("area")
    numbers = survey_settings(s, src, path.resolve().parent)
    if isinstance(area, list):  # from area_file: its polygon(s)
        return Survey(area=hull_of(area), area_parts=tuple(area) if len(area) > 1 else (), source=src, **numbers, **s)
    if not isinstance(area, dict) or len(area) != 1 or next(iter(area)) not in ("polygon", "rectangle"):
        raise SurveyError(f"{src}.area must be {{polygon: [[x, y], ...]}} or {{rectangle: {{center, width_m, "
                          f"length_m}}}}, got {area!r}")
    try:
        if "polygon" in area:
            vertices = np.array(area["polygon"], dtype=float)
        else:
            r = area["rectangle"]
            for name in ("width_m", "length_m"):
                if not float(r[name]) > 0:
                    raise SurveyError(f"{src}.area.rectangle.{name} must be > 0, got {r[name]!r}")
            frame = dem.local_frame(float(r["center"][0]), float(r["center"][1]))
            vertices = rectangle(r["center"], float(r["width_m"]), float(r["length_m"]),
                                 numbers["line_heading_deg"], frame)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise SurveyError(f"{src}.area is malformed: {exc!r}") from None
    return Survey(area=vertices, source=src, **numbers, **s)


def survey_settings(s: dict, src: str, folder: Path) -> dict:
    """Pop the settings of NUMBER_FIELDS, FLAG_FIELDS and TEXT_FIELDS out of the mapping `s`, checked; a
    parent_coverage file relative to `folder`."""
    out = {}
    if s.get("parent_coverage"):
        name = s.pop("parent_coverage")
        if not isinstance(name, str):
            raise SurveyError(f"{src}.parent_coverage must be a file name, got {name!r}")
        file = Path(name).expanduser()
        out["parent_coverage"] = str(file if file.is_absolute() else folder / file)
    s.pop("parent_coverage", None)
    for name in NUMBER_FIELDS:
        if name in s:
            value = s.pop(name)
            try:
                if isinstance(value, bool):
                    raise TypeError
                out[name] = float(value)
            except (TypeError, ValueError):
                raise SurveyError(f"{src}.{name} must be a number, got {value!r}") from None
    for name in FLAG_FIELDS:
        if name in s:
            value = s.pop(name)
            if isinstance(value, str) and value.lower() in ("true", "false"):
                value = value.lower() == "true"
            if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and value in (0, 1):
                value = bool(value)  # a GIS attribute of integer type
            if not isinstance(value, (bool, np.bool_)):
                raise SurveyError(f"{src}.{name} must be true or false, got {value!r}")
            out[name] = bool(value)
    return out


def hull_of(rings: list) -> np.ndarray:
    """The one ring of a one-part area; the convex hull of the vertices of several."""
    if len(rings) == 1:
        return rings[0]
    import shapely

    hull = shapely.MultiPoint(np.vstack(rings)).convex_hull
    return np.asarray(hull.exterior.coords)[:-1]


def _area_from_file(survey_path: Path, name, layer, feature, dem: Dem, src: str) -> list:
    from .area_file import AreaFileError, read_area_parts

    if not isinstance(name, str) or not name:
        raise SurveyError(f"{src}.area_file must be a file name, got {name!r}")
    file = Path(name).expanduser()
    file = file if file.is_absolute() else survey_path.resolve().parent / file
    try:
        return read_area_parts(file, dem, layer=layer, feature=feature)[0]
    except AreaFileError as exc:
        raise SurveyError(f"{src}.area_file: {exc}") from None


def long_axis_heading_deg(area: np.ndarray, frame: LocalFrame) -> float:
    """Heading (degrees from north, in [0, 180)) of the long side of the area's minimum rotated rectangle:
    lines along it need the fewest legs and turns."""
    import shapely

    e, n = frame.forward(area[:, 0], area[:, 1])
    box = np.asarray(shapely.minimum_rotated_rectangle(shapely.Polygon(np.column_stack([e, n]))).exterior.coords)
    sides = np.diff(box[:3], axis=0)
    d = sides[int(np.argmax(np.hypot(sides[:, 0], sides[:, 1])))]
    return float(math.degrees(math.atan2(d[0], d[1])) % 180.0)


def survey_for_area(path, dem: Dem, config, layer=None, feature=None) -> Survey:
    """A Survey of the polygon (or multi-polygon) in an area file (GeoJSON, KML, GeoPackage) with the
    documented defaults (module docstring) and h_c, h_min and speed from `config` (core.params.Config).
    Attributes of the feature named as survey fields (NUMBER_FIELDS, FLAG_FIELDS: a re-fly file's,
    core/mission/refly.py) override the defaults."""
    from .area_file import AreaFileError, read_area_parts

    try:
        rings, props = read_area_parts(path, dem, layer=layer, feature=feature)
    except AreaFileError as exc:
        raise SurveyError(str(exc)) from None
    src = f"{path}: survey"
    known = (*NUMBER_FIELDS, *FLAG_FIELDS, *TEXT_FIELDS)
    settings = survey_settings({k: v for k, v in props.items() if v is not None and k in known},
                               f"{path}: feature attribute", Path(path).resolve().parent)
    area = hull_of(rings)
    cx, cy = area.mean(axis=0)
    base = dict(line_heading_deg=long_axis_heading_deg(area, dem.local_frame(cx, cy)),
                line_spacing_m=DEFAULT_LINE_SPACING_M, clearance_m=config.guidance.clearance_m,
                min_clearance_m=config.guidance.min_clearance_m, speed_mps=config.vehicle.nominal_speed_mps)
    return Survey(area=area, area_parts=tuple(rings) if len(rings) > 1 else (), source=src,
                  **dict(base, **settings))


def display_name(survey: Survey) -> str:
    """The survey's name for a GIS document: its file's name without the folders."""
    text = survey.source[:-len(": survey")] if survey.source.endswith(": survey") else survey.source
    return Path(text).name or text
