"""Terrain: DEM files (dem), the profile along a horizontal path and its cosine-series fit
(profile, series; eq 9-13), and the clearance floor from the true DEM (floor).

May import: core.params, numpy, scipy, rasterio.
"""
