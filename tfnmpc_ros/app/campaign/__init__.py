"""Campaigns: paths x seeds x settings (spec), run locally or on Dask (runner), tabulated (table)."""
