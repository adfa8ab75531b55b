"""Run metrics, one definition for every run: pure-core closed loop, ROS runs, runs read from a bag.

All inputs are plain arrays sampled at the guidance ticks, so any source can be measured alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..guidance.fallback import MODES

# A command within this fraction of the bound range of a bound counts as "on the bound".
ON_BOUND_REL = 1e-6
# A value beyond a bound by more than this (N or m/s) is a violation.
VIOLATION_TOL = 1e-6
# The mine-detection sensor's altitude tolerance: the share of the path flown within this of h_r.
SENSOR_BAND_M = 2.0


def _pct(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if values.size else float("nan")


# The guidance's fallback modes (fallback.MODES) are counted as ticks_<mode> even at zero; any other
# mode a guidance names gets its own ticks_<mode> key too.
# A commanded pitch offset within this of the pitch band counts as inside it (rad).
PITCH_BAND_TOL_RAD = 1e-6


def mode_counts(modes, adjusted=None) -> dict:
    """ticks_<mode> for every mode of `modes` (one name per tick; MODES always present) and, with
    `adjusted` ((K,) bool: a good solve flown with another u0 than its own), ticks_adjusted; {} when no
    tick's mode is known ("" or None)."""
    known = [m for m in (modes or ()) if m]
    if not known:
        return {}
    out = {f"ticks_{m}": 0 for m in MODES}
    for m in known:
        out[f"ticks_{m}"] = out.get(f"ticks_{m}", 0) + 1
    if adjusted is not None:
        out["ticks_adjusted"] = int(np.sum(np.asarray(adjusted, dtype=bool)))
    return out


def status_counts(success, status) -> dict:
    """{solver_failures, budget_cuts}: solves that did not succeed (`success` false), apart those cut off
    by the tick budget (their recorded `status` strings, core/guidance/solvers/result.py)."""
    from ..guidance.solvers import recorded_budget_exceeded

    cuts = int(sum(1 for s in status if recorded_budget_exceeded(s)))
    return {"solver_failures": int(np.sum(~np.asarray(success, dtype=bool))) - cuts, "budget_cuts": cuts}


def compute_metrics(p_x, h, V_T, u, h_r, h_dem, solve_time_s, u_lo, u_hi, V_min,
                    clearance_m: float | None = None, min_clearance_m: float | None = None,
                    floor_slack_m=None, modes=None, adjusted=None, pitch_offset_rad=None,
                    pitch_band_rad: float = 0.0, input_names=("u1", "u2"), V_max: float | None = None) -> dict:
    """Metrics of a run.

    p_x, h, V_T, h_r, h_dem: (K+1,) at the ticks (h_r the reference, h_dem the ground under the vehicle:
    the true ground, which is the DEM without a ground model); u: (K, 2) the bounded inputs the guidance
    commanded (`constrained_inputs`: u, or the thrusts) with bounds u_lo, u_hi and names `input_names`;
    solve_time_s: (K,) (NaN where unknown); clearance_m: h_c, the sensor height the run is to keep above
    the ground: with it the sensor share (within_2m_share) is that of |h - h_dem - h_c| <= 2 m, without it
    of |h - h_r| <= 2 m (within_2m_h_r_share is always the latter); min_clearance_m: h_min, the clearance
    above the ground below which a tick counts as unsafe; floor_slack_m: (K,) largest floor slack of each
    solve, if known; modes: (K,) the fallback mode of each tick, if known (`mode_counts`);
    pitch_offset_rad: (K,) the pitch offset flown with each command, if known: the sensor share then
    counts only the intervals flown inside pitch_band_rad, where the mine-detection sensor faces the
    ground, and pitch_offset_max_deg is the largest |offset|. V_max (soft, the envelope guidance's):
    speed_over_max_mps is how far V_T went above it. Where the worst values were (p_x, m): speed_min_at_m,
    min_clearance_at_m and, for a commanded input beyond a bound, input_violation_{name, value, limit,
    at_m} (outcome.py words the verdict).
    """
    p_x, h, V_T, h_r, h_dem = (np.asarray(a, dtype=float).reshape(-1) for a in (p_x, h, V_T, h_r, h_dem))
    u = np.asarray(u, dtype=float).reshape(-1, 2)
    u_lo, u_hi = np.asarray(u_lo, dtype=float), np.asarray(u_hi, dtype=float)
    err = np.abs(h - h_r)
    span = u_hi - u_lo
    on_bound = (u - u_lo <= ON_BOUND_REL * span) | (u_hi - u <= ON_BOUND_REL * span)
    u_violation = np.maximum(np.max(u_lo - u, initial=0.0), np.max(u - u_hi, initial=0.0))
    v_violation = max(0.0, V_min - float(np.min(V_T)))
    times = np.asarray(solve_time_s, dtype=float).reshape(-1)
    times = times[np.isfinite(times)]
    clearance = h - h_dem
    metrics = {
        "steps": int(u.shape[0]),
        "distance_m": float(p_x[-1] - p_x[0]) if p_x.size else 0.0,
        "altitude_error_rms_m": float(np.sqrt(np.mean(err ** 2))),
        "altitude_error_p95_m": _pct(err, 95),
        "altitude_error_max_m": float(np.max(err)),
        "min_clearance_m": float(np.min(clearance)),
        "min_clearance_at_m": float(p_x[int(np.argmin(clearance))]),
        "speed_min_mps": float(np.min(V_T)),
        "speed_min_at_m": float(p_x[int(np.argmin(V_T))]),
        "speed_max_mps": float(np.max(V_T)),
        "on_bound_fraction": float(np.mean(np.any(on_bound, axis=1))) if u.size else 0.0,
        "on_bound_fraction_u1": float(np.mean(on_bound[:, 0])) if u.size else 0.0,
        "on_bound_fraction_u2": float(np.mean(on_bound[:, 1])) if u.size else 0.0,
        "max_input_violation_n": float(u_violation),
        "max_speed_violation_mps": float(v_violation),
        # the hard bounds of what the guidance commands; V_T's limits are soft (outcome.py)
        "bound_violated": bool(u_violation > VIOLATION_TOL),
        "solve_time_median_ms": _pct(times, 50) * 1e3,
        "solve_time_p99_ms": _pct(times, 99) * 1e3,
        "solve_time_max_ms": float(np.max(times)) * 1e3 if times.size else float("nan"),
    }
    metrics.update(_worst_places(p_x, V_T, V_max, u, u_lo, u_hi, input_names, u_violation))
    # Share of the distance flown (not of the ticks) with the sensor within SENSOR_BAND_M of its height
    # h_c above the ground (or of h_r): each tick interval counts with its downrange length, as within the
    # band when both ends are, and only when flown inside the pitch band (the sensor faces the ground).
    in_band = None
    if pitch_offset_rad is not None and len(pitch_offset_rad) == len(p_x) - 1:
        off = np.abs(np.asarray(pitch_offset_rad, dtype=float))
        in_band = off <= pitch_band_rad + PITCH_BAND_TOL_RAD
        metrics["pitch_offset_max_deg"] = float(np.degrees(off.max(initial=0.0)))
    metrics["within_2m_h_r_share"] = _band_share(p_x, err, in_band)
    metrics["within_2m_share"] = (metrics["within_2m_h_r_share"] if clearance_m is None
                                  else _band_share(p_x, np.abs(clearance - clearance_m), in_band))
    metrics["below_terrain"] = bool(np.min(clearance) < 0.0)
    if clearance_m is not None:
        metrics["clearance_error_rms_m"] = float(np.sqrt(np.mean((clearance - clearance_m) ** 2)))
        metrics["clearance_error_max_m"] = float(np.max(np.abs(clearance - clearance_m)))
    if min_clearance_m is not None:
        metrics["min_clearance_floor_m"] = float(min_clearance_m)
        metrics["steps_below_h_min"] = int(np.sum(clearance < min_clearance_m))
    if floor_slack_m is not None:
        slack = np.asarray(floor_slack_m, dtype=float)
        metrics["floor_slack_max_m"] = float(np.max(slack, initial=0.0))
    metrics.update(mode_counts(modes, adjusted))
    return metrics


def _worst_places(p_x, V_T, V_max, u, u_lo, u_hi, names, u_violation: float) -> dict:
    """How far V_T went above V_max and where (with a V_max), and the worst commanded input beyond its bound."""
    out = {}
    if V_max is not None:
        out["speed_over_max_mps"] = max(0.0, float(np.max(V_T)) - V_max)
        out["speed_max_at_m"] = float(p_x[int(np.argmax(V_T))])
    if u_violation > VIOLATION_TOL:
        out.update(_worst_input(p_x, u, u_lo, u_hi, names))
    return out


def _worst_input(p_x, u, u_lo, u_hi, names) -> dict:
    """The commanded input furthest beyond its bound: its name, value, the bound and where (p_x, m)."""
    beyond = np.maximum(u_lo - u, u - u_hi)  # (K, 2), > 0 outside
    k, j = np.unravel_index(int(np.argmax(beyond)), beyond.shape)
    limit = u_lo[j] if u[k, j] < u_lo[j] else u_hi[j]
    return {"input_violation_name": str(names[j]), "input_violation_value": float(u[k, j]),
            "input_violation_limit": float(limit), "input_violation_at_m": float(p_x[k])}


def _band_share(p_x: np.ndarray, err: np.ndarray, in_band=None) -> float:
    """Share of the distance flown with err <= SENSOR_BAND_M at both ends of a tick interval (and inside the
    pitch band where `in_band` says so)."""
    dp = np.abs(np.diff(p_x))
    inside = (err[:-1] <= SENSOR_BAND_M) & (err[1:] <= SENSOR_BAND_M)
    if in_band is not None:
        inside &= in_band
    return float(np.sum(dp * inside) / np.sum(dp)) if np.sum(dp) > 0 else float("nan")


# Metrics measured against the ground that are also reported against the DEM (key + DEM_SUFFIX) when the true
# ground is not the DEM.
GROUND_KEYS = ("min_clearance_m", "steps_below_h_min", "below_terrain", "clearance_error_rms_m",
               "clearance_error_max_m", "within_2m_share")


def dem_key(key: str) -> str:
    """The name of a ground metric measured against the DEM: min_clearance_m -> min_clearance_dem_m."""
    for unit in ("_m", "_share"):
        if key.endswith(unit):
            return key[: -len(unit)] + "_dem" + unit
    return key + "_dem"


@dataclass(frozen=True)
class BoundedInputs:
    """What the bound metrics measure: (K, 2) values the guidance commanded, their bounds and names."""

    values: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    names: tuple = ("u1", "u2")
    source: str = "commanded"  # or "reconstructed": the thrusts T(x, u) at the logged state (no record)


def constrained_inputs(config, x, u, pitch_offset_rad=None, thrust=None) -> BoundedInputs:
    """The bounded inputs the guidance commanded: u against eq (26)-(27) with the paper's input
    constraints; with guidance.input_constraints = "exact" or the envelope model (whose inputs are the
    thrusts) the thrusts it commanded against Table 1's limits: `thrust` (K, 2), recorded where the
    command was made (RunLog.thrust_n, /tfnmpc/thrust), or when none was recorded (NaN) the thrusts
    T(x_k, u_k) at the logged states x (K+1 or K rows) and pitch offsets (K,) (exact_limits.py)."""
    from ..vehicle.point_mass import input_bounds

    u = np.asarray(u, dtype=float).reshape(-1, 2)
    if config.guidance.input_constraints != "exact" and config.guidance.model != "envelope":
        u_lo, u_hi = input_bounds(config.vehicle)
        return BoundedInputs(u, u_lo, u_hi)
    from ..vehicle.exact_limits import ExactThrustLimits

    lim = ExactThrustLimits(config.vehicle, config.aero, config.truth.pitch_offset_rad)
    if thrust is not None and len(thrust) == len(u) and np.all(np.isfinite(thrust)):
        return BoundedInputs(np.asarray(thrust, dtype=float).reshape(-1, 2), lim.T_lo, lim.T_hi, ("T_R", "T_F"))
    dtheta = 0.0 if pitch_offset_rad is None else np.asarray(pitch_offset_rad, dtype=float)[:len(u)]
    T = lim.thrusts(np.asarray(x, dtype=float)[:len(u)], u, dtheta) if len(u) else np.zeros((0, 2))
    return BoundedInputs(T, lim.T_lo, lim.T_hi, ("T_R", "T_F"), "reconstructed")


def metrics_for_run(log, fit, config, ground=None) -> dict:
    """Metrics of a core RunLog flown over TerrainFit `fit` with Config `config`. `ground` (a
    core/terrain/ground.py GroundProfile, when the true ground is not the DEM) is what clearance and sensor
    height are measured against; the GROUND_KEYS are then also reported against the DEM (dem_key).

    The bound metrics (on bound, violation) are those of what the guidance commanded
    (`constrained_inputs`): u against eq (26)-(27), or with guidance.input_constraints = "exact" and the
    envelope model the thrusts it commanded (RunLog.thrust_n) against Table 1's limits."""
    from ..guidance.transcription import reference_altitude
    from ..terrain.profile import dem_elevation_along

    p_x = log.x[:, 0]
    h_r = reference_altitude(p_x, fit.model.length_m, config.guidance.clearance_m, fit.model.coefficients)
    from ..guidance.model import has_pitch_input

    # the pitch metrics belong to a guidance with a pitch input (the envelope model's band or escape)
    pitch = getattr(log, "pitch_offset_rad", None) if has_pitch_input(config.guidance) else None
    b = constrained_inputs(config, log.x, log.u, pitch, getattr(log, "thrust_n", None))

    def measured(h_ground):
        return compute_metrics(p_x, log.x[:, 1], log.x[:, 2], b.values, h_r, h_ground,
                               log.solve_time_s, b.lo, b.hi, config.vehicle.min_speed_mps,
                               clearance_m=config.guidance.clearance_m, min_clearance_m=config.guidance.min_clearance_m,
                               floor_slack_m=getattr(log, "floor_slack_m", None), modes=getattr(log, "modes", None),
                               adjusted=getattr(log, "adjusted", None),
                               pitch_offset_rad=pitch, pitch_band_rad=config.guidance.pitch_band_rad,
                               input_names=b.names, V_max=soft_speed_max(config))

    h_dem = dem_elevation_along(fit, p_x)
    m = measured(h_dem if ground is None else ground.at(p_x))
    if ground is not None:
        on_dem = measured(h_dem)
        m.update({dem_key(k): on_dem[k] for k in GROUND_KEYS if k in on_dem})
    m.update(status_counts(log.success, log.status))
    work = getattr(log, "work_s", None)
    work = np.asarray([] if work is None else work, dtype=float)
    work = work[np.isfinite(work)]
    if work.size:  # an emulated tick budget: the work each tick did on the calibrated clock
        m["work_time_p99_ms"], m["work_time_max_ms"] = _pct(work, 99) * 1e3, float(work.max()) * 1e3
    m["reached_end"] = bool(log.reached_end)
    m["flight_time_s"] = float(log.t[-1])
    return m


def soft_speed_max(config) -> float | None:
    """V_max of the guidance that plans with it (the envelope model's), else None."""
    return config.vehicle.max_speed_mps if config.guidance.model == "envelope" else None


# A rotor thrust within this of a limit counts as saturated (N).
SATURATION_TOL_N = 1e-3
# A commanded thrust beyond a limit by more than this counts as outside (N).
OUTSIDE_TOL_N = 1e-6


def thrust_shares(config, log) -> dict:
    """Shares of ticks with a rotor thrust on a limit, and with a command asking for thrusts outside them.

    Saturated: the rotors' actual thrust at each tick's end (truth model, RunLog.extra columns 3:5) or,
    without a truth model, the thrusts the guidance commanded (RunLog.thrust_n), within SATURATION_TOL_N
    of a Table 1 limit. Outside: the exact
    thrust map of the command at the logged state beyond a limit by more than OUTSIDE_TOL_N.
    """
    from ..vehicle.exact_limits import ExactThrustLimits
    from ..vehicle.point_mass import thrusts

    lim = ExactThrustLimits(config.vehicle, config.aero, config.truth.pitch_offset_rad)
    n = len(log.u)
    if n == 0:
        return {"thrust_saturated_fraction": math.nan, "thrust_outside_fraction": math.nan}
    own = getattr(log, "thrust_n", None)
    if own is None or len(own) != n:  # a log without them: eq (24)-(25), or the exact ones at the logged state
        own = lim.thrusts(log.x[:n], log.u) if config.guidance.input_constraints == "exact" else \
            thrusts(log.u, config.vehicle)
    if log.extra is not None:
        own = log.extra[1:n + 1, 3:5]
    on = np.any((own <= lim.T_lo + SATURATION_TOL_N) | (own >= lim.T_hi - SATURATION_TOL_N), axis=1)
    return {"thrust_saturated_fraction": float(on.mean()),
            "thrust_outside_fraction": float(np.mean(lim.excess(log.x[:n], log.u) > OUTSIDE_TOL_N))}


def held_pitch(config) -> float:
    """theta_hold (rad): the trim pitch plus truth.pitch_offset_rad, the attitude the mission holds."""
    from ..vehicle.aero import calibrate

    return calibrate(config.vehicle, config.aero).theta_trim + config.truth.pitch_offset_rad


def truth_metrics(log, config) -> dict:
    """Truth-model extras: max |theta - theta_hold| (deg) and the thrust shares of `thrust_shares`."""
    dev = float(np.degrees(np.abs(log.extra[:, 0] - held_pitch(config)).max()))
    return {"theta_deviation_max_deg": dev, **thrust_shares(config, log)}


_LABELS = [
    ("distance_m", "distance flown", "m", "{:.1f}"),
    ("flight_time_s", "flight time", "s", "{:.1f}"),
    ("steps", "guidance steps", "", "{}"),
    ("altitude_error_rms_m", "|h - h_r| RMS", "m", "{:.3f}"),
    ("altitude_error_p95_m", "|h - h_r| p95", "m", "{:.3f}"),
    ("altitude_error_max_m", "|h - h_r| max", "m", "{:.3f}"),
    ("min_clearance_m", "min clearance above ground", "m", "{:.2f}"),
    ("min_clearance_dem_m", "min clearance above DEM", "m", "{:.2f}"),
    ("steps_below_h_min", "ticks below h_min", "", "{}"),
    ("steps_below_h_min_dem", "ticks below h_min above DEM", "", "{}"),
    ("floor_slack_max_m", "max floor slack", "m", "{:.3f}"),
    ("clearance_error_rms_m", "sensor height error RMS", "m", "{:.3f}"),
    ("clearance_error_rms_dem_m", "sensor height err RMS (DEM)", "m", "{:.3f}"),
    ("within_2m_share", "sensor within +-2 m of h_c", "", "{:.1%}"),
    ("within_2m_dem_share", "... of h_c above DEM", "", "{:.1%}"),
    ("within_2m_h_r_share", "path within +-2 m of h_r", "", "{:.1%}"),
    ("speed_min_mps", "V_T min", "m/s", "{:.3f}"),
    ("speed_max_mps", "V_T max", "m/s", "{:.3f}"),
    ("on_bound_fraction", "steps with u on a bound", "", "{:.1%}"),
    ("max_input_violation_n", "commanded beyond its bound", "N", "{:.2e}"),
    ("bound_violated", "a command beyond its bounds", "", "{}"),
    ("max_speed_violation_mps", "V_T below V_min (soft) by", "m/s", "{:.2e}"),
    ("solver_failures", "solver failures", "", "{}"),
    ("budget_cuts", "solves cut by the tick budget", "", "{}"),
    ("ticks_nmpc", "ticks flown: NMPC", "", "{}"),
    ("ticks_plan", "ticks flown: previous plan", "", "{}"),
    ("ticks_shifted", "ticks flown: shifted solution", "", "{}"),
    ("ticks_track", "ticks flown: path plan tracked", "", "{}"),
    ("ticks_safe", "ticks flown: safe command", "", "{}"),
    ("ticks_escape", "ticks flown: escape", "", "{}"),
    ("pitch_offset_max_deg", "largest pitch offset", "deg", "{:.2f}"),
    ("ticks_adjusted", "NMPC ticks with u0 adjusted", "", "{}"),
    ("solve_time_median_ms", "solve time median", "ms", "{:.2f}"),
    ("solve_time_p99_ms", "solve time p99", "ms", "{:.2f}"),
    ("work_time_p99_ms", "emulated tick work p99", "ms", "{:.2f}"),
    ("work_time_max_ms", "emulated tick work max", "ms", "{:.2f}"),
    ("reached_end", "reached end of path", "", "{}"),
]


def format_metrics(metrics: dict) -> str:
    """Human-readable table of the metrics that are present."""
    known = {key for key, *_ in _LABELS}
    # modes without a label of their own (a guidance may name more than MODES)
    extra = [(k, f"ticks in mode {k[6:]}", "", "{}") for k in metrics
             if k.startswith("ticks_") and k not in known]
    lines = []
    for key, label, unit, fmt in _LABELS + extra:
        if key in metrics:
            value = metrics[key]
            text = fmt.format(value) if not (isinstance(value, float) and math.isnan(value)) else "n/a"
            lines.append(f"  {label:<28} {text:>12} {unit}")
    return "\n".join(lines)
