"""Survey areas drawn in a GIS: one polygon from a GeoJSON, KML or GeoPackage file, in the DEM's CRS.

Files are read with pyogrio (GDAL's vector drivers, bundled in its wheel; LIBKML reads KML folders as
layers), geometries checked with shapely, and vertices reprojected from the CRS the file declares into
the DEM's with pyproj (KML and GeoJSON are WGS 84 lon/lat by definition).

Which polygon: the one polygon of the file; `layer` (name or 0-based index) picks a layer of a file
with several, `feature` (its name, i.e. the KML Placemark name or a `name` field, or its 0-based index
in the layer) a feature of a layer with several. A name matches exactly or, when only one does, ignoring
case (`--feature field a` picks "Field A"). A closed line (first vertex = last) counts as a
polygon. Errors name the file, and the layer and feature: an empty geometry, an open line, a polygon
that crosses itself or has holes, several polygons and no choice, or no polygon at all.

`read_area_parts` also takes a multi-polygon (one feature of several parts, e.g. the gaps a survey left,
core/mission/refly.py) as an area of several parts, and returns the feature's attributes with it (a
re-fly file carries its survey settings there).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..terrain.dem import Dem

__all__ = ["AREA_SUFFIXES", "GisError", "AreaFileError", "AreaFeature", "read_area", "read_area_parts", "dem_crs",
           "to_lonlat"]

AREA_SUFFIXES = (".geojson", ".json", ".kml", ".gpkg")
_NAME_FIELDS = ("name", "Name", "NAME", "title")


class GisError(ValueError):
    """Coordinates that cannot be put into or out of the DEM's CRS."""


class AreaFileError(GisError):
    """A survey-area file that gives no single usable polygon (names the file, layer and feature)."""


@dataclass(frozen=True)
class AreaFeature:
    layer: str
    index: int
    name: str
    geometry: object  # shapely geometry, or None
    crs: str | None   # the CRS its layer declares
    properties: dict = None  # the feature's attributes (field name -> value)

    def where(self, path) -> str:
        return f"{path}: layer {self.layer!r}, feature {self.index}" + (f" ({self.name!r})" if self.name else "")


def dem_crs(dem: Dem):
    """The DEM's horizontal CRS as a pyproj CRS (None if it has none). ESRI's keyword form 'GEOGRAPHIC'
    is WGS 84 lon/lat."""
    import pyproj

    if dem.crs is None:
        return None
    if dem.crs.upper() == "GEOGRAPHIC":
        return pyproj.CRS.from_epsg(4326)
    try:
        crs = pyproj.CRS.from_user_input(dem.crs)
    except pyproj.exceptions.CRSError:
        return None
    return crs.to_2d() if crs.is_compound or len(crs.axis_info) > 2 else crs


def to_lonlat(dem: Dem):
    """A function (x, y) in the DEM's CRS -> (lon, lat) in WGS 84 degrees; ValueError if the DEM has no CRS."""
    import pyproj

    crs = dem_crs(dem)
    if crs is None:
        if dem.geographic:
            return lambda x, y: (np.asarray(x, float), np.asarray(y, float))
        raise GisError(f"{dem.source}: the DEM has no CRS, so its coordinates cannot be given as lon/lat")
    t = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    return lambda x, y: tuple(np.asarray(v) for v in t.transform(np.asarray(x, float), np.asarray(y, float)))


def _features(path: Path, layer) -> list[AreaFeature]:
    import pyogrio
    import pyogrio.raw
    import shapely
    from pyogrio.errors import DataLayerError, DataSourceError

    try:
        layers = [str(name) for name, _kind in pyogrio.list_layers(path)]
    except (DataSourceError, OSError) as exc:
        raise AreaFileError(f"{path}: cannot read the survey area: {exc}") from None
    if layer is not None:
        chosen = layers[layer] if isinstance(layer, int) and 0 <= layer < len(layers) else \
            _named(layers, layer, lambda name: name)
        if chosen is None:
            raise AreaFileError(f"{path}: no layer {layer!r} (layers: {layers}; --layer, or layer: in a survey YAML)")
        layers = [chosen]
    out = []
    for name in layers:
        try:
            meta, _fids, geometry, fields = pyogrio.raw.read(path, layer=name)
        except (DataSourceError, DataLayerError) as exc:
            raise AreaFileError(f"{path}: layer {name!r}: cannot read it: {exc}") from None
        names = [str(f) for f in meta["fields"]]
        labels = _labels(names, fields, len(geometry))
        for i, wkb in enumerate(geometry):
            g = None if wkb is None else shapely.from_wkb(wkb)
            props = {key: values[i] for key, values in zip(names, fields)}
            out.append(AreaFeature(name, i, labels[i], g, meta.get("crs"), props))
    return out


def _labels(field_names, fields, count) -> list[str]:
    for key in _NAME_FIELDS:
        if key in field_names:
            values = fields[field_names.index(key)]
            return ["" if v is None else str(v) for v in values]
    return [""] * count


def _as_rings(f: AreaFeature, path, multi: bool) -> list:
    """The (K, 2) vertices of a feature's polygon, or of each part of a multi-polygon when `multi`."""
    g = f.geometry
    if g is not None and g.geom_type == "MultiPolygon" and (multi or len(g.geoms) == 1):
        return [_as_ring(f, path, part) for part in g.geoms]
    return [_as_ring(f, path, g)]


def _as_ring(f: AreaFeature, path, g) -> np.ndarray:
    """(K, 2) vertices of a feature's polygon g (closing vertex dropped); AreaFileError naming it otherwise."""
    import shapely
    import shapely.validation

    if g is None or g.is_empty:
        raise AreaFileError(f"{f.where(path)}: the geometry is empty")
    if g.geom_type == "MultiPolygon":
        raise AreaFileError(f"{f.where(path)}: a multi-polygon of {len(g.geoms)} parts; "
                            "draw the area as one polygon")
    if g.geom_type in ("LineString", "LinearRing"):
        xy = np.asarray(g.coords)[:, :2]
        if len(xy) < 4 or not np.allclose(xy[0], xy[-1]):
            raise AreaFileError(f"{f.where(path)}: an open line, not a closed polygon (its ends are "
                                f"{xy[0].tolist()} and {xy[-1].tolist()})")
        g = shapely.Polygon(xy)
    if g.geom_type != "Polygon":
        raise AreaFileError(f"{f.where(path)}: a {g.geom_type}, not a polygon")
    if len(g.interiors):
        raise AreaFileError(f"{f.where(path)}: the polygon has {len(g.interiors)} hole(s); a survey area has none")
    if not g.is_valid:
        raise AreaFileError(f"{f.where(path)}: the polygon is not simple: {shapely.validation.explain_validity(g)}")
    xy = np.asarray(g.exterior.coords)[:-1, :2]
    if len(xy) < 3 or g.area <= 0.0:
        raise AreaFileError(f"{f.where(path)}: the polygon encloses no area")
    return xy


def _named(items: list, name, name_of):
    """The item whose name is `name`; failing that, the one whose name matches it ignoring case when only one
    does; else None (or, for several exact matches, a list of them)."""
    exact = [i for i in items if name_of(i) == name]
    if exact:
        return exact[0] if len(exact) == 1 else exact
    folded = [i for i in items if str(name_of(i)).casefold() == str(name).casefold()]
    return folded[0] if len(folded) == 1 else (folded or None)


def _pick(features: list[AreaFeature], path, feature) -> AreaFeature:
    if feature is not None:
        if isinstance(feature, int) and not isinstance(feature, bool):
            hits = [f for f in features if f.index == feature]
        else:
            found = _named(features, feature, lambda f: f.name)
            hits = [] if found is None else found if isinstance(found, list) else [found]
        if not hits:
            names = [f.name or f.index for f in features]
            raise AreaFileError(f"{path}: no feature {feature!r} (features: {names})")
        if len(hits) > 1:
            raise AreaFileError(f"{path}: {len(hits)} features match {feature!r}, in layers "
                                f"{sorted({f.layer for f in hits})}: give the layer too (--layer, or layer: in a "
                                "survey YAML)")
        return hits[0]
    if not features:
        raise AreaFileError(f"{path}: the file holds no feature")
    polygons = [f for f in features if f.geometry is not None and not f.geometry.is_empty
                and f.geometry.geom_type in ("Polygon", "MultiPolygon")]
    closed = [f for f in features if f.geometry is not None and f.geometry.geom_type in ("LineString", "LinearRing")
              and len(f.geometry.coords) >= 4 and np.allclose(f.geometry.coords[0], f.geometry.coords[-1])]
    candidates = polygons or closed
    if len(candidates) > 1:
        listed = ", ".join(f"{c.layer}/{c.name or c.index}" for c in candidates[:10])
        listed += ", ..." if len(candidates) > 10 else ""
        raise AreaFileError(f"{path}: {len(candidates)} polygons ({listed}) and no choice: name one with --feature "
                            "(and --layer if needed), or feature: (layer:) in a survey YAML")
    if candidates:
        return candidates[0]
    return features[0] if len(features) == 1 else _no_polygon(features, path)


def _no_polygon(features, path):
    kinds = sorted({"empty" if f.geometry is None or f.geometry.is_empty else f.geometry.geom_type for f in features})
    raise AreaFileError(f"{path}: no polygon among its {len(features)} features ({', '.join(kinds)})")


def read_area(path, dem: Dem, layer=None, feature=None) -> np.ndarray:
    """(K, 2) vertices of the file's survey polygon in the DEM's CRS (module docstring)."""
    return _read(path, dem, layer, feature, multi=False)[0][0]


def read_area_parts(path, dem: Dem, layer=None, feature=None) -> tuple[list, dict]:
    """([(K_i, 2) vertices of each part in the DEM's CRS], the feature's attributes): a polygon or a
    multi-polygon (module docstring)."""
    return _read(path, dem, layer, feature, multi=True)


def _read(path, dem: Dem, layer, feature, multi: bool) -> tuple[list, dict]:
    import pyproj

    path = Path(path)
    if not path.is_file():
        raise AreaFileError(f"{path}: survey area file not found")
    chosen = _pick(_features(path, layer), path, feature)
    rings = _as_rings(chosen, path, multi)
    file_crs = chosen.crs
    if file_crs is None:
        raise AreaFileError(f"{chosen.where(path)}: the file declares no CRS; save it with one (e.g. EPSG:4326)")
    target = dem_crs(dem)
    if target is None:
        raise AreaFileError(f"{path}: the DEM {dem.source} has no CRS to reproject the area into")
    t = pyproj.Transformer.from_crs(pyproj.CRS.from_user_input(file_crs), target, always_xy=True)
    out = []
    for xy in rings:
        x, y = t.transform(xy[:, 0], xy[:, 1])
        ring = np.column_stack([x, y])
        if not np.all(np.isfinite(ring)):
            raise AreaFileError(f"{chosen.where(path)}: the area does not reproject into the DEM's CRS ({dem.crs})")
        out.append(ring)
    return out, dict(chosen.properties or {})
