"""The campaign's table: one row per run, its columns and types, the CSV written as runs finish and the
Parquet written at the end (pyarrow).

Columns (in this order):
  inputs    run, path, replicate, seed (the run's truth.seed), setting, design, dem (the DEM as named in
            campaign.dems, else the params' terrain.dem_file), overrides (JSON), tick_budget,
            config_sha (hash of every parameter the run flew, campaign_spec.config_digest), model
            (sim.model), input_constraints, h_c_m, h_min_m, waypoints, x0, y0, x1, y1 (first and last
            waypoint), vertices, length_m, relief_m (DEM max - min along the path), fit_rms_m (fit
            error against the DEM)
  metrics   every value of core/metrics.metrics_for_run (METRIC_COLUMNS; work_time_*: the emulated
            work time per tick under an emulated tick budget)
  verdict   verdict, verdict_clearance_held_m, verdict_clearance_escape_m, verdict_rms_held_m,
            verdict_rms_escape_m (the optima's RMS |h - h_r|), verdict_status (design verdict)
  timing    solve_time_median_ms, solve_time_p99_ms, solve_time_max_ms, optimum_solve_s, wall_s
  error     "" or the exception of a failed run
Everything but the timing columns is a function of the campaign file and the code only: that is the
deterministic table (`deterministic_table`), the same on every run of the same campaign on the same
machine, whatever the worker count or scheduler. In the Parquet file waypoints is a list of [x, y];
in the CSV it is JSON. Missing and undefined values (a failed run's metrics, NaN) are null in the
Parquet file; in the CSV a missing value is empty and an undefined one nan.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pyarrow as pa

INPUT_TYPES = {
    "run": pa.int64(), "path": pa.int64(), "replicate": pa.int64(), "seed": pa.int64(), "setting": pa.string(),
    "design": pa.string(), "dem": pa.string(), "overrides": pa.string(), "tick_budget": pa.string(),
    "config_sha": pa.string(),
    "model": pa.string(), "input_constraints": pa.string(), "h_c_m": pa.float64(), "h_min_m": pa.float64(),
    "waypoints": pa.list_(pa.list_(pa.float64(), 2)), "x0": pa.float64(), "y0": pa.float64(), "x1": pa.float64(),
    "y1": pa.float64(), "vertices": pa.int64(), "length_m": pa.float64(), "relief_m": pa.float64(),
    "fit_rms_m": pa.float64(),
}
_INT_METRICS = ("steps", "steps_below_h_min", "solver_failures", "budget_cuts", "steps_below_h_min_dem")
_BOOL_METRICS = ("below_terrain", "bound_violated", "reached_end")
METRIC_TYPES = {name: (pa.int64() if name in _INT_METRICS else pa.bool_() if name in _BOOL_METRICS
                       else pa.float64()) for name in (
    "altitude_error_rms_m", "altitude_error_max_m", "altitude_error_p95_m", "min_clearance_m", "steps_below_h_min",
    "below_terrain", "clearance_error_rms_m", "floor_slack_max_m", "within_2m_share", "speed_min_mps",
    "speed_max_mps", "on_bound_fraction", "on_bound_fraction_u1", "on_bound_fraction_u2", "max_input_violation_n",
    "max_speed_violation_mps", "bound_violated", "solver_failures", "steps", "distance_m", "flight_time_s",
    "reached_end", "budget_cuts",
    # with truth.ground_* the clearance metrics above are against the true ground; these against the DEM
    "min_clearance_dem_m", "steps_below_h_min_dem", "within_2m_dem_share")}
# Metrics only some runs have (the fallback's modes: closed loops; a pitch input; an emulated tick
# budget): null elsewhere.
OPTIONAL_METRIC_TYPES = {**{f"ticks_{m}": pa.int64() for m in ("escape", "track", "shifted", "plan", "safe")},
                         **{name: pa.float64() for name in ("pitch_offset_max_deg", "work_time_p99_ms",
                                                            "work_time_max_ms")}}
# The verdict of a run of design verdict (its other metric columns are empty): level, the clearances of the
# held-attitude and pitch-free optima, and the solver status of one that failed.
VERDICT_TYPES = {"verdict": pa.string(), "verdict_clearance_held_m": pa.float64(),
                 "verdict_clearance_escape_m": pa.float64(), "verdict_rms_held_m": pa.float64(),
                 "verdict_rms_escape_m": pa.float64(), "verdict_status": pa.string()}
TIMING_TYPES = {"solve_time_median_ms": pa.float64(), "solve_time_p99_ms": pa.float64(),
                "solve_time_max_ms": pa.float64(), "optimum_solve_s": pa.float64(), "wall_s": pa.float64()}
TYPES = {**INPUT_TYPES, **METRIC_TYPES, **OPTIONAL_METRIC_TYPES, **VERDICT_TYPES, **TIMING_TYPES,
         "error": pa.string()}
COLUMNS = list(TYPES)
METRIC_COLUMNS = list(METRIC_TYPES)
OPTIONAL_METRIC_COLUMNS = list(OPTIONAL_METRIC_TYPES)
VERDICT_COLUMNS = list(VERDICT_TYPES)
TIMING_COLUMNS = list(TIMING_TYPES)
SCHEMA = pa.schema([pa.field(name, t) for name, t in TYPES.items()])
METADATA_KEY = b"tfnmpc.campaign"


def _text(value) -> str:
    if hasattr(value, "item") and not hasattr(value, "__len__"):
        value = value.item()  # numpy scalar: repr(np.float64(x)) is "np.float64(x)"
    if value is None:
        return ""
    if isinstance(value, float):
        # repr: the CSV round-trips bit for bit; "nan" as earlier campaign CSVs (bench_terrain_safe reads them)
        return "nan" if math.isnan(value) else repr(value)
    if isinstance(value, (list, tuple)):
        return json.dumps(value)
    return str(value)


def _parse(name: str, text: str):
    if text == "":
        return "" if TYPES[name] == pa.string() else None
    t = TYPES[name]
    if t == pa.int64():
        return int(text)
    if t == pa.float64():
        return float(text)
    if t == pa.bool_():
        if text not in ("True", "False"):
            raise ValueError(f"column {name}: expected True or False, got {text!r}")
        return text == "True"
    if name == "waypoints":
        return json.loads(text)
    return text


def clean(row: dict, nan_to_none: bool = False) -> dict:
    """A row with every column and numpy scalars as Python values (NaN as None if `nan_to_none`)."""
    out = {}
    for name in COLUMNS:
        v = row.get(name)
        if v is not None and hasattr(v, "item") and not isinstance(v, (list, tuple)):
            v = v.item()  # numpy scalar
        if nan_to_none and isinstance(v, float) and math.isnan(v):
            v = None
        if v is not None and TYPES[name] == pa.float64() and not isinstance(v, bool):
            v = float(v)
        if TYPES[name] == pa.string() and v is None:  # text: missing is "" (a CSV cannot tell them apart)
            v = ""
        out[name] = v
    return out


class CsvLog:
    """campaign.csv, one line per finished run, flushed at once: an interrupted campaign keeps them."""

    def __init__(self, path: Path, rows: list[dict]):
        self.fh = open(path, "w", newline="")
        self.w = csv.DictWriter(self.fh, fieldnames=COLUMNS)
        self.w.writeheader()
        for r in rows:
            self.add(r)

    def add(self, row: dict) -> None:
        self.w.writerow({k: _text(row.get(k)) for k in COLUMNS})
        self.fh.flush()

    def close(self) -> None:
        self.fh.close()


def read_csv(path: Path) -> list[dict]:
    """Rows of a campaign.csv written by CsvLog. Lines that do not parse (the last one, cut short by
    a kill) are left out, and so is a file of another layout: those runs are flown again."""
    if not path.exists():
        return []
    rows = []
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames != COLUMNS:
            return []
        for r in reader:
            if None in r or any(v is None for v in r.values()):
                continue  # too many or too few fields
            try:
                rows.append({k: _parse(k, v) for k, v in r.items()})
            except (ValueError, TypeError):
                continue
    return rows


def write_parquet(path: Path, rows: list[dict], spec: dict) -> pa.Table:
    import pyarrow.parquet as pq

    ordered = sorted(rows, key=lambda r: r["run"])
    table = pa.Table.from_pylist([clean(r, nan_to_none=True) for r in ordered], schema=SCHEMA)
    table = table.replace_schema_metadata({METADATA_KEY: json.dumps(spec, sort_keys=True).encode()})
    pq.write_table(table, path)
    return table


def deterministic_table(path) -> pa.Table:
    """The campaign.parquet at `path` without its timing columns and metadata, in run order."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    table = table.drop_columns([c for c in TIMING_COLUMNS if c in table.column_names])
    return table.sort_by("run").replace_schema_metadata(None)


def campaign_metadata(path) -> dict:
    """The spec stored with a campaign.parquet (campaign_spec.CampaignSpec.describe)."""
    import pyarrow.parquet as pq

    meta = pq.read_schema(path).metadata or {}
    return json.loads(meta.get(METADATA_KEY, b"{}"))
