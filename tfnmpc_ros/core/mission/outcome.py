"""Whether a flown run passed: the verdict of `tfnmpc run`, `mission`, `survey` and `report` on the run
metrics (metrics.py), judged on what the guidance controls, each message naming the bound, its limit and
the value, and where (`on leg K` for a survey's legs, `at P m` downrange along the path).

Failures (a run exits 1):
  - the end of the path not reached;
  - below the terrain, or below h_min above the true DEM (terrain safety, whatever the cause);
  - a commanded input outside its bounds by more than metrics.VIOLATION_TOL: u outside the paper's box
    (eq 26-27), or with guidance.input_constraints = exact and the envelope model the thrusts the guidance
    commanded (recorded where the command is made: RunLog.thrust_n, /tfnmpc/thrust) outside Table 1's
    limits. The guidance makes every command exact for its constraints (core/guidance/input_set.py), so
    this is a fault of the guidance, not of the weather;
  - V_T below V_min (or, for the envelope guidance, above V_max) by more than SPEED_TOLERANCE_MPS.
Reported, not failed (`excursions`): V_T beyond a speed limit by up to SPEED_TOLERANCE_MPS. The speed
limits are soft in the guidance (exact penalties on a slack, ocp.py): its plan keeps them, while the flown
airspeed follows gusts, the truth model's actuator lags and the noise of the state the guidance sees,
which no command inside the limits takes away.

Math names: V_T the true airspeed, V_min, V_max its limits (m/s), h_min the clearance floor (m).
"""

from __future__ import annotations

import sys

from .metrics import VIOLATION_TOL

# How far V_T may go beyond a speed limit in flight and still be a reported excursion (m/s). The light
# turbulence of config/truth_windy.yaml moves the airspeed by about 1.3 m/s (1 sigma, Dryden at 30 m)
# and dips 0.35 m/s below V_min on the default path; V_min = 22 m/s sits about 3.7 m/s above the wing's
# stall speed with the full weight on it (aero model, alpha = stall_alpha_rad), so 1 m/s keeps most of
# that margin.
SPEED_TOLERANCE_MPS = 1.0


def _where(metrics: dict, key: str, on: str) -> str:
    at = metrics.get(key)
    return f"{on} at {at:.0f} m" if at is not None else on


def _speed_findings(metrics: dict, V_min: float, V_max: float | None, on: str) -> list[tuple[bool, str]]:
    """(beyond the tolerance, message) for each speed limit V_T crossed."""
    out = []
    below = metrics.get("max_speed_violation_mps", 0.0)
    if below > VIOLATION_TOL:  # beyond round-off (a plan riding V_min meets it to the solver's tolerance)
        out.append((below > SPEED_TOLERANCE_MPS,
                    f"V_T {metrics['speed_min_mps']:.2f} m/s below V_min {V_min:g} m/s"
                    f"{_where(metrics, 'speed_min_at_m', on)}"))
    above = metrics.get("speed_over_max_mps", 0.0)
    if V_max is not None and above > VIOLATION_TOL:
        out.append((above > SPEED_TOLERANCE_MPS,
                    f"V_T {metrics['speed_max_mps']:.2f} m/s above V_max {V_max:g} m/s"
                    f"{_where(metrics, 'speed_max_at_m', on)}"))
    return out


def terrain_failures(metrics: dict, on: str = "") -> list[str]:
    """The terrain-safety part of `failures`: below the ground, or below h_min above it (the true ground
    when the run flew over one, metrics' *_dem keys; else the DEM)."""
    ground = "the ground" if "min_clearance_dem_m" in metrics else "the DEM"
    if metrics.get("below_terrain"):
        return [f"below the terrain: clearance {metrics['min_clearance_m']:.2f} m above {ground}"
                f"{_where(metrics, 'min_clearance_at_m', on)}"]
    if metrics.get("steps_below_h_min", 0) > 0:
        return [f"clearance {metrics['min_clearance_m']:.2f} m above {ground} below h_min "
                f"{metrics['min_clearance_floor_m']:g} m{_where(metrics, 'min_clearance_at_m', on)} "
                f"({metrics['steps_below_h_min']} ticks below it)"]
    return []


def failures(metrics: dict, config, on: str = "") -> list[str]:
    """Why the run failed (module docstring), [] if it passed. `on`: " on leg K" for a survey leg."""
    out = []
    if not metrics.get("reached_end", False):
        out.append(f"the end of the path was not reached{on} (flown {metrics.get('distance_m', 0.0):.0f} m)")
    out += terrain_failures(metrics, on)
    if metrics.get("bound_violated"):
        name, value, limit = (metrics.get(k) for k in ("input_violation_name", "input_violation_value",
                                                        "input_violation_limit"))
        if name is None:  # metrics of an older record: the size of the violation only
            out.append(f"a commanded input beyond its bound by {metrics['max_input_violation_n']:.3g} N{on}")
        else:
            side = "above" if value > limit else "below"
            out.append(f"commanded {name} {value:.2f} N {side} its limit {limit:g} N"
                       f"{_where(metrics, 'input_violation_at_m', on)}")
    V_max = config.vehicle.max_speed_mps if config.guidance.model == "envelope" else None
    out += [f"{text}: beyond the {SPEED_TOLERANCE_MPS:g} m/s tolerance of the soft speed limits"
            for beyond, text in _speed_findings(metrics, config.vehicle.min_speed_mps, V_max, on) if beyond]
    return out


def excursions(metrics: dict, config, on: str = "") -> list[str]:
    """Soft-limit excursions within the tolerance: reported, not failed (module docstring)."""
    V_max = config.vehicle.max_speed_mps if config.guidance.model == "envelope" else None
    return [f"{text} (a soft limit; within the {SPEED_TOLERANCE_MPS:g} m/s tolerance: reported, not failed)"
            for beyond, text in _speed_findings(metrics, config.vehicle.min_speed_mps, V_max, on) if not beyond]


def speed_warning(config, speed_mps: float, what: str) -> str | None:
    """A warning before flight when the speed a survey or mission is configured to fly (`what` says which
    setting) sits at a speed limit, within SPEED_TOLERANCE_MPS: every gust then takes V_T beyond it."""
    V_min = config.vehicle.min_speed_mps
    if speed_mps - V_min < SPEED_TOLERANCE_MPS:
        return (f"{what} = {speed_mps:g} m/s sits at V_min = {V_min:g} m/s (within {SPEED_TOLERANCE_MPS:g} m/s): "
                f"V_T will dip below it in gusts, and more than {SPEED_TOLERANCE_MPS:g} m/s below fails the run")
    if config.guidance.model == "envelope":
        V_max = config.vehicle.max_speed_mps - config.guidance.max_speed_margin_mps
        if V_max - speed_mps < SPEED_TOLERANCE_MPS:
            return (f"{what} = {speed_mps:g} m/s sits at the V_max the guidance plans with, {V_max:g} m/s "
                    f"(vehicle.max_speed_mps - guidance.max_speed_margin_mps, within {SPEED_TOLERANCE_MPS:g} m/s)")
    return None


def print_verdict(metrics: dict, config, label: str = "") -> int:
    """Show a run's verdict: its excursions as notes on stdout, each failure on stderr (`label` prefixes
    the lines, e.g. "[launcher] "); the exit code, 1 if it failed, else 0."""
    for note in excursions(metrics, config):
        print(f"{label}note: {note}", flush=True)
    failed = failures(metrics, config)
    for why in failed:
        print(f"{label}FAILED: {why}", file=sys.stderr, flush=True)
    return 1 if failed else 0
