"""The sensor's swath over a survey plan: where the lines go, how far each leg runs, what stays uncovered.

Math names (horizontal, metres, in the survey's local ENU frame, as core/mission/survey.py):
  A            the area: one or more simple polygons (parts), vertices in the local frame
  t, n         unit vectors along and across the legs; u = r . t, w = r . n
  S            swath: the width across the track the sensor sees (survey.swath_m)
  d            line spacing; w_k the line of leg k
  B_k          the band of line k: |w - w_k| <= S / 2, the ground its legs can see
  R(leg)       a leg's swath rectangle: its surveyed stretch [u_a, u_b] on w_k, widened by S / 2 each side
  U            the union of the R(leg); A \\ U is what the plan leaves uncovered

Lines (`line_offsets`): ceil((W - S - 2 SLIVER_M) / d) + 1 lines, at least floor(W / d) (the plan of a survey
without a swath, kept where it already covers), centred across the area's width W = w_max - w_min.
Centred, the outermost lines lie at most S / 2 (+ SLIVER_M) inside the area's edges, so with d <= S every w of the
area is in some band.

Leg ends (`cover_ends`): a line's intervals inside A are where its centre crosses A, but the band
around it can hold more of A (a slanted edge, a tip between two lines). Each piece of A \\ U inside a
band is given to the leg whose stretch grows least to cover it (a new leg on the line when that is
cheaper by more than NEW_LEG_COST_SPACINGS spacings, or when the line has none), and U is computed
again, until nothing in a band is left uncovered or MAX_PASSES passes were made. Pieces in no band (a
spacing wider than the swath, a DEM edge) stay uncovered: `plan_coverage` reports them.

`plan_coverage` measures a plan: the area, the part of it no leg's swath rectangle covers (each piece
with its size and centroid), and how much of the lead-ins and turns lies over the area (the sensor's
data there are not planned coverage: a lead-in is where the guidance settles, a turn is not flown on a
leg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

MAX_PASSES = 20
MIN_PIECE_M2 = 1.0            # pieces of A \ U smaller than this are rounding, not gaps,
SLIVER_M = 0.5                # and so are those no wider than 2 SLIVER_M: the precision of a drawn polygon
NEW_LEG_COST_SPACINGS = 3.0   # a new leg (a turn and a lead-in more) costs this many spacings of extension


def axes(heading_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(t, n): unit vectors along and across the legs of a line heading (degrees clockwise from north)."""
    psi = math.radians(heading_deg)
    return np.array([math.sin(psi), math.cos(psi)]), np.array([math.cos(psi), -math.sin(psi)])


def line_offsets(w_min: float, w_max: float, spacing_m: float, swath_m: float) -> np.ndarray:
    """w_k of the lines across [w_min, w_max] (module docstring); empty when the area is narrower than
    one spacing and no swath is given."""
    W = w_max - w_min
    count = int(math.floor(W / spacing_m))
    if swath_m > 0:
        count = max(count, int(math.ceil(max(W - swath_m - 2 * SLIVER_M, 0.0) / spacing_m)) + 1)
    if count < 1:
        return np.zeros(0)
    offset = 0.5 * (W - (count - 1) * spacing_m)
    return w_min + offset + spacing_m * np.arange(count)


def _polygon(parts_uw):
    import shapely

    polys = [shapely.Polygon(p) for p in parts_uw]
    return polys[0] if len(polys) == 1 else shapely.MultiPolygon(polys)


def _rect(a: float, b: float, w_k: float, half: float):
    import shapely

    lo, hi = min(a, b), max(a, b)
    return shapely.box(lo, w_k - half, max(hi, lo + 1e-9), w_k + half)


def _pieces(geom) -> list:
    if geom.is_empty:
        return []
    parts = getattr(geom, "geoms", [geom])
    return [g for g in parts if g.geom_type == "Polygon" and g.area >= MIN_PIECE_M2
            and not g.buffer(-SLIVER_M).is_empty]


def cover_ends(parts_uw, lines: np.ndarray, intervals: list, swath_m: float, spacing_m: float) -> list:
    """The intervals [(u_a, u_b), ...] of each line (u_a < u_b, in the order of `lines`), grown or added so
    that the bands cover the area (module docstring). `parts_uw`: the area's polygons in (u, w)."""
    import shapely

    A = _polygon(parts_uw)
    half = 0.5 * swath_m
    out = [sorted((float(a), float(b)) for a, b in iv) for iv in intervals]
    for _ in range(MAX_PASSES):
        rects = [_rect(a, b, w_k, half) for w_k, iv in zip(lines, out) for a, b in iv]
        gaps = _pieces(A.difference(shapely.union_all(rects)) if rects else A)
        changed = False
        for piece in gaps:
            best = None
            for k, w_k in enumerate(lines):
                part = piece.intersection(shapely.box(-1e12, w_k - half, 1e12, w_k + half))
                if part.is_empty or part.area < MIN_PIECE_M2:
                    continue
                lo, _w0, hi, _w1 = part.bounds
                for j, (a, b) in enumerate(out[k]):
                    cost = max(0.0, a - lo) + max(0.0, hi - b)
                    if best is None or cost < best[0]:
                        best = (cost, k, j, lo, hi)
                new_cost = (hi - lo) + NEW_LEG_COST_SPACINGS * spacing_m if out[k] else hi - lo
                if best is None or new_cost < best[0]:
                    best = (new_cost, k, None, lo, hi)
            if best is None:
                continue  # in no band: stays uncovered
            _cost, k, j, lo, hi = best
            if j is None:
                out[k] = sorted(out[k] + [(lo, hi)])
            else:
                a, b = out[k][j]
                out[k][j] = (min(a, lo), max(b, hi))
            out[k] = _merged(out[k])
            changed = True
        if not changed:
            break
    return out


def _merged(iv: list) -> list:
    """Sorted intervals with overlapping ones joined."""
    out = []
    for a, b in sorted(iv):
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


@dataclass(frozen=True)
class Gap:
    """A piece of the area no planned swath covers (local ENU frame)."""

    area_m2: float
    centroid_en: tuple
    polygon: object = field(repr=False)  # shapely Polygon, local ENU


@dataclass(frozen=True)
class PlanCoverage:
    area_m2: float
    uncovered_m2: float
    gaps: tuple                      # Gap, largest first
    lead_in_over_area_m: float       # length of lead-in centre lines inside the area
    turn_over_area_m: float          # length of turn arcs inside the area

    @property
    def covered_share(self) -> float:
        return 1.0 - self.uncovered_m2 / self.area_m2 if self.area_m2 > 0 else math.nan

    @property
    def complete(self) -> bool:
        return not self.gaps

    def as_dict(self) -> dict:
        return {"area_m2": self.area_m2, "uncovered_m2": self.uncovered_m2, "covered_share": self.covered_share,
                "gaps": [{"area_m2": g.area_m2, "centroid_en_m": list(g.centroid_en)} for g in self.gaps],
                "lead_in_over_area_m": self.lead_in_over_area_m, "turn_over_area_m": self.turn_over_area_m}


def area_polygon_en(rings_en):
    """The area (a list of (K, 2) rings in the local frame) as one shapely geometry."""
    return _polygon([np.asarray(r, dtype=float) for r in rings_en])


def swath_rectangle_en(start_en, end_en, swath_m: float):
    """The swath rectangle of a straight stretch from start_en to end_en (local frame)."""
    import shapely

    s, e = np.asarray(start_en, dtype=float), np.asarray(end_en, dtype=float)
    d = e - s
    length = float(np.hypot(*d))
    if length <= 0:
        return shapely.Polygon()
    nrm = np.array([-d[1], d[0]]) / length * 0.5 * swath_m
    return shapely.Polygon([s - nrm, e - nrm, e + nrm, s + nrm])


def plan_coverage(rings_en, stretches_en, swath_m: float, lead_ins_en=(), turns_en=()) -> PlanCoverage:
    """What the surveyed stretches' swaths leave of the area (module docstring). `stretches_en`: (2, 2)
    start and end of each leg's surveyed stretch; `lead_ins_en`, `turns_en`: polylines (local frame)."""
    import shapely

    A = area_polygon_en(rings_en)
    rects = [swath_rectangle_en(s[0], s[1], swath_m) for s in stretches_en]
    left = A.difference(shapely.union_all(rects)) if rects else A
    gaps = sorted((Gap(float(p.area), (float(p.centroid.x), float(p.centroid.y)), p) for p in _pieces(left)),
                  key=lambda g: -g.area_m2)

    def inside(lines) -> float:
        return float(sum(A.intersection(shapely.LineString(np.asarray(p, dtype=float))).length
                         for p in lines if len(p) >= 2))

    return PlanCoverage(float(A.area), float(sum(g.area_m2 for g in gaps)), tuple(gaps), inside(lead_ins_en),
                        inside(turns_en))
