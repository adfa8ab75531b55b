"""The re-fly plan: the parts of a survey area left without valid sensor data, and a survey over them.

The gaps (core/mission/coverage.gap_polygons) become the parts of a new survey area (survey.area_parts)
with every setting of the survey that left them (h_c, h_min, speed, spacing, swath, tolerances,
lead-ins) but the line heading, which the flyability verdict chooses among the candidates of
core/mission/heading.py (the survey's own heading first). The lines run over the gaps' convex hull and
each gap gets the legs its swath bands need (core/mission/swath.py), so the re-fly plan covers every gap
as far as the plan of the survey itself covered its area.

`write_gaps` writes them for a GIS and for `tfnmpc survey --survey gaps.geojson`: one feature, a
MultiPolygon of the gaps in lon/lat, whose attributes are the re-fly survey's settings (survey.NUMBER_FIELDS,
FLAG_FIELDS) and `parent_coverage`, the parent's coverage raster next to it, so the re-fly's report adds
its coverage to the parent's. gaps.kml holds the same polygons.
"""

from __future__ import annotations

import dataclasses
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .survey import Survey, hull_of

SETTINGS = ("clearance_m", "min_clearance_m", "speed_mps", "line_spacing_m", "lead_in_m", "lead_out_m", "swath_m",
            "height_tolerance_m", "pitch_band_deg", "min_coverage", "size_lead_in", "max_lead_in_m")


def gap_rings_dem(gaps_en, frame) -> list:
    """The gap polygons (shapely, local frame) as (K, 2) rings in DEM coordinates."""
    out = []
    for g in gaps_en:
        xy = np.asarray(g.exterior.coords, dtype=float)[:-1]
        x, y = frame.inverse(xy[:, 0], xy[:, 1])
        out.append(np.column_stack([x, y]))
    return out


def gaps_survey(parent: Survey, rings_dem: list, parent_coverage: str = "") -> Survey:
    """A survey of the gaps with the parent's settings (module docstring)."""
    src = parent.source[:-len(": survey")] if parent.source.endswith(": survey") else parent.source
    parts = tuple(rings_dem) if len(rings_dem) > 1 else ()
    return dataclasses.replace(parent, area=hull_of(rings_dem), area_parts=parts, source=f"re-fly of {src}: survey",
                               parent_coverage=parent_coverage)


def refly_choice(survey: Survey, dem, config, headings=None, on_leg=None):
    """The heading the verdict likes best for the re-fly survey and its plan (core/mission/heading.py)."""
    from .heading import choose_heading

    return choose_heading(survey, dem, config, headings, on_leg)


def _lonlat_rings(rings_dem, dem) -> list:
    from .area_file import to_lonlat

    f = to_lonlat(dem)
    out = []
    for r in rings_dem:
        lon, lat = f(r[:, 0], r[:, 1])
        ring = [[round(float(a), 8), round(float(b), 8)] for a, b in zip(np.ravel(lon), np.ravel(lat))]
        out.append(ring + ring[:1])
    return out


def write_gaps(out_dir, rings_dem: list, survey: Survey, dem, parent_coverage: str = "") -> list[Path]:
    """gaps.geojson and gaps.kml in out_dir (module docstring); `survey` the re-fly survey (its heading)."""
    from .gis_export import KML_NS, kml_polygons

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rings = _lonlat_rings(rings_dem, dem)
    props = {"name": "gaps", "line_heading_deg": float(survey.line_heading_deg),
             **{k: getattr(survey, k) for k in SETTINGS}}
    if parent_coverage:
        props["parent_coverage"] = parent_coverage
    doc = {"type": "FeatureCollection", "name": "gaps",
           "features": [{"type": "Feature", "properties": props,
                         "geometry": {"type": "MultiPolygon", "coordinates": [[r] for r in rings]}}]}
    paths = [out_dir / "gaps.geojson", out_dir / "gaps.kml"]
    paths[0].write_text(json.dumps(doc) + "\n")
    ET.register_namespace("", KML_NS)
    root = ET.Element(f"{{{KML_NS}}}kml")
    d = ET.SubElement(root, f"{{{KML_NS}}}Document")
    ET.SubElement(d, f"{{{KML_NS}}}name").text = "gaps"
    ET.SubElement(d, f"{{{KML_NS}}}description").text = (
        f"{len(rings)} parts of the survey area not covered by valid sensor data; re-fly at line heading "
        f"{survey.line_heading_deg:g} deg: tfnmpc survey --survey gaps.geojson")
    style = ET.SubElement(d, f"{{{KML_NS}}}Style", id="gap")
    ET.SubElement(ET.SubElement(style, f"{{{KML_NS}}}LineStyle"), f"{{{KML_NS}}}color").text = "ff0000ff"
    ET.SubElement(ET.SubElement(style, f"{{{KML_NS}}}PolyStyle"), f"{{{KML_NS}}}color").text = "800000ff"
    kml_polygons(d, rings, "gap", [f"gap {i + 1}" for i in range(len(rings))])
    ET.indent(root)
    ET.ElementTree(root).write(paths[1], encoding="UTF-8", xml_declaration=True)
    return paths
