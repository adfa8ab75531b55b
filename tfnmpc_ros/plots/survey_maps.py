"""Survey maps in lon/lat (WGS 84) over a hillshade of the DEM with its elevation scale: the plan before
flight (legs coloured by verdict, the swath gaps), the flight (tracks coloured by the clearance error)
and the coverage (cells seen with valid data, seen without, not seen; the gaps and the re-fly legs).

Inputs are plain arrays in DEM coordinates plus a function to lon/lat (core/mission/area_file.to_lonlat),
so the maps draw the same whatever the DEM's CRS. A colour scale that clips says so: its bar has arrows
and its label the largest value."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

VERDICT_COLOURS = {"flyable": "#1a9850", "marginal": "#fee08b", "escape": "#f46d43", "unflyable": "#d73027",
                   "": "#4575b4"}
MARGIN_M = 150.0


class Basemap:
    """The hillshade and elevation of the DEM around a set of points, drawn into lon/lat axes."""

    def __init__(self, dem, frame, to_lonlat, points_dem, margin_m: float = MARGIN_M):
        pts = np.vstack([np.asarray(p, dtype=float).reshape(-1, 2) for p in points_dem])
        e, n = frame.forward(pts[:, 0], pts[:, 1])
        lo = np.array([np.min(e), np.min(n)]) - margin_m
        hi = np.array([np.max(e), np.max(n)]) + margin_m
        xmin, xmax, ymin, ymax = dem.extent
        (e0, e1), (n0, n1) = (np.sort(np.asarray(v, dtype=float))
                              for v in frame.forward(np.array([xmin, xmax]), np.array([ymin, ymax])))
        lo, hi = np.maximum(lo, [e0, n0]), np.minimum(hi, [e1, n1])
        ge = np.linspace(lo[0], hi[0], int(min(500, max(2, (hi[0] - lo[0]) / 10.0))))
        gn = np.linspace(lo[1], hi[1], int(min(500, max(2, (hi[1] - lo[1]) / 10.0))))
        gx, gy = frame.inverse(*np.meshgrid(ge, gn))
        self.z = dem.elevation_at(gx, gy)
        self.lon, self.lat = (np.asarray(v) for v in to_lonlat(gx, gy))
        self.dx, self.dy = float(ge[1] - ge[0]), float(gn[1] - gn[0])
        self.to_lonlat = to_lonlat
        self.datum = dem.vertical_datum or "datum undeclared"

    def figure(self):
        """A figure sized to the map's shape (the map 8 in wide, its scales below and beside it)."""
        lat0 = float(np.mean(self.lat))
        ratio = float(np.ptp(self.lat)) / max(float(np.ptp(self.lon)) * math.cos(math.radians(lat0)), 1e-12)
        return plt.subplots(figsize=(10.5, float(np.clip(8.0 * ratio + 2.4, 4.0, 14.0))), layout="constrained")

    def lonlat(self, points_dem) -> np.ndarray:
        p = np.asarray(points_dem, dtype=float).reshape(-1, 2)
        lon, lat = self.to_lonlat(p[:, 0], p[:, 1])
        return np.column_stack([np.ravel(lon), np.ravel(lat)])

    def draw(self, fig, ax) -> None:
        from matplotlib.colors import LightSource

        z = np.nan_to_num(self.z, nan=float(np.nanmean(self.z)))
        shade = LightSource(azdeg=315, altdeg=45).hillshade(z, vert_exag=2.0, dx=self.dx, dy=self.dy)
        ax.pcolormesh(self.lon, self.lat, shade, cmap="gray", shading="auto", rasterized=True)
        mesh = ax.pcolormesh(self.lon, self.lat, self.z, cmap="terrain", alpha=0.45, shading="auto", rasterized=True)
        fig.colorbar(mesh, ax=ax, location="bottom", shrink=0.6, aspect=40, label=f"DEM elevation [m] ({self.datum})")
        lat0 = float(np.mean(self.lat))
        ax.set_aspect(1.0 / math.cos(math.radians(lat0)))
        ax.set_xlim(float(np.min(self.lon)), float(np.max(self.lon)))
        ax.set_ylim(float(np.min(self.lat)), float(np.max(self.lat)))
        ax.set_xlabel("longitude [deg]")
        ax.set_ylabel("latitude [deg]")
        ax.ticklabel_format(useOffset=False)
        from matplotlib.ticker import MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.yaxis.set_major_locator(MaxNLocator(6))

    def area(self, ax, rings_dem, label: str = "survey area") -> None:
        for i, ring in enumerate(rings_dem):
            a = self.lonlat(ring)
            ax.plot(*np.vstack([a, a[:1]]).T, "--", color="k", lw=1.2, label=label if i == 0 else None)

    def polygons(self, ax, polys_dem, colour: str, label: str) -> None:
        from matplotlib.patches import Polygon

        for i, ring in enumerate(polys_dem):
            ax.add_patch(Polygon(self.lonlat(ring), closed=True, facecolor=colour, alpha=0.45, edgecolor=colour,
                                 hatch="///", lw=1.0, label=label if i == 0 else None))


def _save(fig, out) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out


def fig_plan_map(out, base: Basemap, rings_dem, legs, turns=(), gaps_dem=(), swaths_dem=(), title: str = "") -> Path:
    """The plan: `legs` [(the whole leg (2, 2), its surveyed stretch (2, 2) DEM coordinates, verdict level,
    label)],
    `swaths_dem` the swath rectangles of the surveyed stretches."""
    from matplotlib.patches import Polygon

    fig, ax = base.figure()
    base.draw(fig, ax)
    for i, ring in enumerate(swaths_dem):
        ax.add_patch(Polygon(base.lonlat(ring), closed=True, facecolor="#e0f3f8", alpha=0.45, edgecolor="#4575b4",
                             lw=0.4,
                             label="swath" if i == 0 else None))
    base.area(ax, rings_dem)
    for t in turns:
        ax.plot(*base.lonlat(t).T, ":", color="0.2", lw=1.0)
    shown = set()
    for whole, stretch, level, label in legs:
        ax.plot(*base.lonlat(whole).T, "-", color="0.15", lw=1.2)
        s = base.lonlat(stretch)
        ax.plot(*s.T, "-", color=VERDICT_COLOURS.get(level, "#4575b4"), lw=3.0,
                label=(level or "not judged") if level not in shown else None,
                path_effects=_outline())
        shown.add(level)
        ax.annotate(label, s[0], fontsize=8, xytext=(3, 3), textcoords="offset points")
    base.polygons(ax, gaps_dem, "#d73027", "not covered by the swaths")
    ax.plot([], [], "-", color="0.15", lw=1.2, label="lead-in, lead-out")
    ax.plot([], [], ":", color="0.2", lw=1.0, label="turn")
    ax.set_title(title or "Survey plan: legs coloured by verdict")
    ax.legend(loc="upper right", fontsize=8)
    return _save(fig, out)


def _outline():
    from matplotlib import patheffects

    return [patheffects.Stroke(linewidth=5.0, foreground="0.1"), patheffects.Normal()]


def fig_survey_map(out, base: Basemap, rings_dem, legs, turns=(), limit_m: float = 3.0, title: str = "") -> Path:
    """The flight: `legs` [(points (K, 2) DEM coordinates, clearance error (K,), label)] coloured by the
    error on a +-limit_m scale; values beyond it are drawn at the end colours, and the bar says so."""
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize

    fig, ax = base.figure()
    base.draw(fig, ax)
    base.area(ax, rings_dem)
    for t in turns:
        ax.plot(*base.lonlat(t).T, ":", color="0.25", lw=1.0)
    norm, lc, worst = Normalize(-limit_m, limit_m), None, 0.0
    for points, err, label in legs:
        p = base.lonlat(points)
        mid = 0.5 * (np.asarray(err)[:-1] + np.asarray(err)[1:])
        worst = max(worst, float(np.nanmax(np.abs(err))) if len(err) else 0.0)
        lc = LineCollection(np.stack([p[:-1], p[1:]], axis=1), cmap="coolwarm", norm=norm, linewidths=2.5)
        lc.set_path_effects(_outline())
        lc.set_array(mid)
        ax.add_collection(lc)
        ax.annotate(label, p[0], fontsize=8, xytext=(3, 3), textcoords="offset points")
    if lc is not None:
        clipped = worst > limit_m
        fig.colorbar(lc, ax=ax, shrink=0.8, extend="both" if clipped else "neither",
                     label="clearance error h - h_DEM - h_c [m]")
        if clipped:  # the scale clips: say so on the map
            ax.text(0.01, 0.01, f"colour scale clipped at +-{limit_m:g} m (arrows); largest |error| {worst:.1f} m",
                    transform=ax.transAxes, fontsize=8, va="bottom", bbox=dict(facecolor="white", alpha=0.8))
    ax.set_title(title or "Survey: legs coloured by clearance error")
    ax.legend(loc="upper right", fontsize=8)
    return _save(fig, out)


def fig_coverage_map(out, base: Basemap, grid, maps, rings_dem, gaps_dem=(), refly_legs=(), title: str = "",
                     area_label: str = "survey area") -> Path:
    """The coverage raster (core/mission/coverage.py): in-area cells seen with valid data, seen without
    valid data, not seen; the gaps outlined and the re-fly legs (DEM coordinates, (2, 2) each)."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    fig, ax = base.figure()
    base.draw(fig, ax)
    rows, cols = grid.shape
    xe = grid.x0 + grid.dx * np.arange(cols + 1)
    ye = grid.y0 - grid.dy * np.arange(rows + 1)
    X, Y = np.meshgrid(xe, ye)
    lon, lat = (np.asarray(v).reshape(X.shape) for v in base.to_lonlat(X.ravel(), Y.ravel()))
    state = np.where(maps.valid, 2.0, np.where(maps.passes > 0, 1.0, 0.0))
    state = np.where(maps.in_area, state, np.nan)
    colours = ListedColormap(["#fdae61", "#d73027", "#1a9850"])
    ax.pcolormesh(lon, lat, state, cmap=colours, vmin=-0.5, vmax=2.5, alpha=0.6, shading="flat", rasterized=True)
    base.area(ax, rings_dem, area_label)
    base.polygons(ax, gaps_dem, "#67001f", "gap (re-fly area)")
    for i, leg in enumerate(refly_legs):
        ax.plot(*base.lonlat(leg).T, "-", color="#2166ac", lw=2.0, label="re-fly leg" if i == 0 else None)
    handles = [Patch(color="#1a9850", alpha=0.6, label="valid sensor data"),
               Patch(color="#d73027", alpha=0.6, label="seen, not valid"),
               Patch(color="#fdae61", alpha=0.6, label="not seen")]
    ax.legend(handles=handles + ax.get_legend_handles_labels()[0], loc="upper right", fontsize=8)
    ax.set_title(title or f"Coverage: {maps.covered_share:.1%} of the area")
    return _save(fig, out)
