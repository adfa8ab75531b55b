"""Every tunable value of tfnmpc_ros, defined once.

Defaults are the paper's Table 1 (vehicle) and Table 2 (guidance). YAML files in `config/` only
override them. Files use the ROS 2 params-file layout (`<node or /**>: ros__parameters: {...}`) so the
same files drive the ROS nodes and the ROS-free `tfnmpc` command. Parameter names are
`<section>.<field>`, e.g. `guidance.horizon_steps`.

Types are strict, as in ROS: a float field must be written as a float (`5.0`, not `5`), so a file that
loads here also loads in a node.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

__all__ = [
    "ConfigError",
    "VehicleParams",
    "GuidanceParams",
    "TerrainParams",
    "SimParams",
    "AeroParams",
    "TruthParams",
    "Config",
    "config_dir",
    "load_config",
    "read_params_file",
]


class ConfigError(ValueError):
    """A parameter file or value is invalid. The message names the file and/or the parameter."""


def _positive(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{_section(obj)}.{name} must be a finite number > 0, got {value!r}")


def param(default, description: str, lo=None, hi=None, dynamic: bool = False):
    """A dataclass field with its ROS parameter description: the one definition of a parameter.

    lo, hi: inclusive range shown by `ros2 param describe` (strict bounds such as "> 0" are checked by
    the dataclass validation); dynamic: may change in flight (the node's on-set callback validates it),
    otherwise read-only.
    """
    return field(default=default, metadata={"description": description, "range": (lo, hi),
                                            "read_only": not dynamic})


def describe(cls: type, name: str) -> dict:
    """{description, range, read_only} of field `name` of section dataclass `cls`."""
    for f in fields(cls):
        if f.name == name:
            meta = dict(f.metadata)
            return {"description": meta.get("description", ""), "range": meta.get("range", (None, None)),
                    "read_only": meta.get("read_only", True)}
    raise KeyError(name)


def _section(obj: Any) -> str:
    return getattr(obj, "SECTION", type(obj).__name__)


@dataclass(frozen=True)
class VehicleParams:
    """Table 1 of the paper. Thrust limits feed the input bounds of eq (26)-(27)."""

    SECTION = "vehicle"
    mass_kg: float = param(18.7, 'vehicle mass m (kg), Table 1', lo=0.0, hi=10000.0)
    nominal_speed_mps: float = param(25.0, 'nominal true airspeed V_bar_T (m/s), Table 1', lo=0.0, hi=200.0)
    nominal_drag_n: float = param(22.9, 'nominal drag D_bar at trim (N), Table 1', lo=-100000.0, hi=100000.0)
    nominal_lift_n: float = param(172.6, 'nominal lift L_bar at trim (N), Table 1', lo=-100000.0, hi=100000.0)
    rear_thrust_min_n: float = param(
        0.0,
        'rear rotor thrust T_R lower limit (N), must be < rear_thrust_max_n',
        lo=-100000.0, hi=100000.0)
    rear_thrust_max_n: float = param(75.0, 'rear rotor thrust T_R upper limit (N)', lo=-100000.0, hi=100000.0)
    front_thrust_min_n: float = param(
        0.0,
        'front rotor thrust T_F lower limit (N), must be < front_thrust_max_n',
        lo=-100000.0, hi=100000.0)
    front_thrust_max_n: float = param(
        45.0,
        'front rotor thrust T_F upper limit (N)',
        lo=-100000.0, hi=100000.0)
    min_speed_mps: float = param(
        22.0,
        'minimum true airspeed V_T,min (m/s), eq (28); must be <= nominal_speed_mps',
        lo=0.0, hi=200.0)
    gravity_mps2: float = param(9.81, 'gravitational acceleration g (m/s^2)', lo=0.0, hi=100.0)

    def __post_init__(self) -> None:
        _positive(self, "mass_kg", "nominal_speed_mps", "min_speed_mps", "gravity_mps2")
        for lo, hi in (("rear_thrust_min_n", "rear_thrust_max_n"),
                       ("front_thrust_min_n", "front_thrust_max_n")):
            a, b = getattr(self, lo), getattr(self, hi)
            if not (math.isfinite(a) and math.isfinite(b) and a < b):
                raise ConfigError(f"vehicle.{lo} ({a}) must be finite and < vehicle.{hi} ({b})")
        for name in ("nominal_drag_n", "nominal_lift_n"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"vehicle.{name} must be finite")
        if self.min_speed_mps > self.nominal_speed_mps:
            raise ConfigError(
                f"vehicle.min_speed_mps ({self.min_speed_mps}) exceeds "
                f"vehicle.nominal_speed_mps ({self.nominal_speed_mps})")


@dataclass(frozen=True)
class GuidanceParams:
    """Table 2 of the paper plus the terrain-safe extensions and solver settings.

    Time grid of the horizon: `fine_steps` intervals of `step_s` (the command period), then
    `horizon_steps - fine_steps` intervals of `coarse_step_s`. `fine_steps = horizon_steps` is the
    paper's uniform grid. The clearance floor (h >= h_floor + min_clearance_m on every predicted state)
    and the V_T >= V_min bound are soft: exact penalties on slack variables (ocp.py).
    """

    SECTION = "guidance"
    step_s: float = param(0.1, 'discretisation interval dt = command period (s), > 0', lo=0.0, hi=10.0)
    horizon_steps: int = param(20, 'horizon length N (intervals)', lo=1, hi=1000)
    clearance_m: float = param(
        30.0,
        'clearance h_c above the terrain model (m), h_r = h_t + h_c, eq (32). One source: '
        "terrain_server's value, sent in /tfnmpc/terrain_model; settable in flight on terrain_server",
        lo=0.0, hi=10000.0, dynamic=True)
    fine_steps: int = param(
        8,
        'horizon intervals of step_s before the coarse ones (fine_steps = horizon_steps: uniform grid)',
        lo=1, hi=1000)
    coarse_step_s: float = param(
        1.25,
        'length of the later horizon intervals (s), >= step_s',
        lo=0.0, hi=100.0)
    floor_enabled: bool = param(
        True,
        'clearance floor h >= floor + min_clearance_m on the predicted states (soft)')
    min_clearance_m: float = param(
        10.0,
        'h_min: smallest allowed height above the true terrain floor (m); settable in flight',
        lo=0.0, hi=10000.0, dynamic=True)
    # Exact penalty on the floor slack s (m) and the speed slack v (m/s), per stage, scaled like the
    # stage cost by interval length / step_s: w_l1 * s + w_l2 * s^2.
    floor_weight_l1: float = param(
        1000.0,
        'exact-penalty weight on the floor slack (per m)',
        lo=0.0, hi=1000000000.0, dynamic=True)
    floor_weight_l2: float = param(
        100.0,
        'quadratic penalty weight on the floor slack (per m^2)',
        lo=0.0, hi=1000000000.0, dynamic=True)
    speed_weight_l1: float = param(
        10000.0,
        'exact-penalty weight on the V_min slack (per m/s)',
        lo=0.0, hi=1000000000.0, dynamic=True)
    speed_weight_l2: float = param(
        100.0,
        'quadratic penalty weight on the V_min slack (per (m/s)^2)',
        lo=0.0, hi=1000000000.0, dynamic=True)
    # Floor samples the solver sees: a window of this many terrain.floor_spacing_m samples that
    # starts just behind the vehicle (the last slot holds the maximum of the rest of the path).
    floor_window_points: int = param(
        128,
        'floor samples the solver sees (window along the path)',
        lo=2, hi=100000)
    # Path plan (core/plan.py): a coarse whole-path optimum flown once per path; its state at the end
    # of the preview is the target of a terminal cost (the cost-to-go the preview cannot see).
    plan_enabled: bool = param(
        True,
        'terminal cost towards a coarse whole-path plan of the path (core/plan.py)')
    plan_step_s: float = param(
        1.0,
        'interval of the whole-path plan (s)',
        lo=0.0, hi=100.0)
    plan_max_iterations: int = param(
        1000,
        'iteration limit of the plan solve (IPOPT); a plan that does not converge is not used',
        lo=1, hi=100000)
    plan_margin_m: float = param(
        2.0,
        'the plan keeps this much above h_min, so tracking it never leans on the floor (m)',
        lo=0.0, hi=1000.0)
    plan_weight_downrange: float = param(
        100.0,
        'terminal weight on (p_x,N - p_x,plan)^2 (per m^2)',
        lo=0.0, hi=1000000000.0, dynamic=True)
    plan_weight_altitude: float = param(
        1000.0,
        'terminal weight on (h_N - h_plan)^2 (per m^2)',
        lo=0.0, hi=1000000000.0, dynamic=True)
    plan_weight_flight_path: float = param(
        100000.0,
        'terminal weight on (gamma_N - gamma_plan)^2 (per rad^2)',
        lo=0.0, hi=1000000000.0, dynamic=True)
    plan_weight_speed: float = param(
        1.0,
        'terminal weight on (V_N - V_plan)^2 (per (m/s)^2)',
        lo=0.0, hi=1000000000.0, dynamic=True)
    # Beyond these deviations each terminal term grows linearly (its pull is bounded by 2 W delta).
    plan_scale_downrange_m: float = param(
        10.0, 'deviation of p_x,N beyond which its terminal cost grows linearly (m)', lo=0.0, hi=1e6, dynamic=True)
    plan_scale_altitude_m: float = param(
        5.0, 'deviation of h_N beyond which its terminal cost grows linearly (m)', lo=0.0, hi=1e6, dynamic=True)
    plan_scale_speed_mps: float = param(
        2.0, 'deviation of V_N beyond which its terminal cost grows linearly (m/s)', lo=0.0, hi=1e6, dynamic=True)
    plan_scale_flight_path_rad: float = param(
        0.05, 'deviation of gamma_N beyond which its terminal cost grows linearly (rad)', lo=0.0, hi=10.0,
        dynamic=True)
    weight_speed: float = param(
        0.01,
        'cost weight w_VT on (V_T - V_bar)^2, eq (33), Table 2',
        lo=0.0, hi=1000000000.0, dynamic=True)
    weight_altitude: float = param(
        1.0,
        'cost weight w_h on (h - h_r)^2, eq (33), Table 2',
        lo=0.0, hi=1000000000.0, dynamic=True)
    weight_u1: float = param(
        0.0016,
        'cost weight w_u1 on u1^2, eq (33), Table 2',
        lo=0.0, hi=1000000000.0, dynamic=True)
    weight_u2: float = param(
        0.0016,
        'cost weight w_u2 on u2^2, eq (33), Table 2',
        lo=0.0, hi=1000000000.0, dynamic=True)
    # The OCP has this many + 1 cosine-coefficient parameter slots; smaller fits are zero-padded,
    # so a re-fit never rebuilds the solver.
    max_terrain_order: int = param(
        63,
        'cosine-coefficient slots of the NLP minus one (fits up to this order n)',
        lo=0, hi=1000)
    # core/solvers.py. sqp's C code is compiled on first use and cached (README "Solver back-ends").
    solver: str = param("sqp", 'NLP solver: sqp (converged SQP on compiled C code), rti (one SQP '
                        'iteration per tick, converged safe start) or ipopt (the reference)')
    tolerance: float = param(1e-10, 'IPOPT tolerance (tol), > 0', lo=0.0, hi=1.0)
    max_iterations: int = param(200, 'iteration limit of IPOPT (max_iter) and of the SQP', lo=1, hi=100000)

    # Input constraints: "paper" = the box bounds on u of eq (26)-(27); "exact" = the rotor thrusts
    # T_R, T_F themselves within Table 1's limits through eq (14)-(15) at each predicted state, with
    # the attitude held and D, L from the aero model (core/exact_limits.py; uses the aero.* section).
    input_constraints: str = param("paper", 'input constraints: paper (box on u, eq 26-27) or exact '
                                   '(T_R, T_F within limits through eq 14-15)')

    SOLVERS = ("ipopt", "sqp", "rti")  # core/solvers.py back-ends
    INPUT_CONSTRAINTS = ("paper", "exact")

    def __post_init__(self) -> None:
        _positive(self, "step_s", "clearance_m", "tolerance", "coarse_step_s", "plan_step_s", "plan_scale_downrange_m",
                  "plan_scale_altitude_m", "plan_scale_speed_mps", "plan_scale_flight_path_rad")
        for name in ("horizon_steps", "max_iterations", "plan_max_iterations"):
            if getattr(self, name) < 1:
                raise ConfigError(f"guidance.{name} must be >= 1, got {getattr(self, name)}")
        if self.max_terrain_order < 0:
            raise ConfigError(f"guidance.max_terrain_order must be >= 0, got {self.max_terrain_order}")
        if not 1 <= self.fine_steps <= self.horizon_steps:
            raise ConfigError(f"guidance.fine_steps must be in [1, guidance.horizon_steps = "
                              f"{self.horizon_steps}], got {self.fine_steps}")
        if self.coarse_step_s < self.step_s:
            raise ConfigError(f"guidance.coarse_step_s ({self.coarse_step_s}) must be >= guidance.step_s "
                              f"({self.step_s})")
        if self.floor_window_points < 2:
            raise ConfigError(f"guidance.floor_window_points must be >= 2, got {self.floor_window_points}")
        if not (math.isfinite(self.min_clearance_m) and self.min_clearance_m >= 0):
            raise ConfigError(f"guidance.min_clearance_m must be finite and >= 0, got {self.min_clearance_m!r}")
        for name in ("weight_speed", "weight_altitude", "weight_u1", "weight_u2", "floor_weight_l1",
                     "floor_weight_l2", "speed_weight_l1", "speed_weight_l2", "plan_weight_downrange", "plan_weight_altitude",
                     "plan_weight_flight_path", "plan_weight_speed", "plan_margin_m"):
            w = getattr(self, name)
            if not (math.isfinite(w) and w >= 0):
                raise ConfigError(f"guidance.{name} must be finite and >= 0, got {w!r}")
        if self.solver not in self.SOLVERS:
            raise ConfigError(f"guidance.solver must be one of {self.SOLVERS}, got {self.solver!r}")
        if self.input_constraints == "exact" and self.solver != "ipopt":
            # measured: sqpmethod + qrqp do not converge on the nonlinear thrust rows (README)
            raise ConfigError(f"guidance.input_constraints = exact needs guidance.solver = ipopt, got "
                              f"{self.solver!r} (config/exact_constraints.yaml sets both)")
        if self.input_constraints not in self.INPUT_CONSTRAINTS:
            raise ConfigError(f"guidance.input_constraints must be one of {self.INPUT_CONSTRAINTS}, "
                              f"got {self.input_constraints!r}")

    def paper_design(self) -> "GuidanceParams":
        """These settings with the paper's own design: a uniform grid, no floor, no path plan, solved by
        IPOPT (the reference solver) (config/paper.yaml)."""
        return dataclasses.replace(self, fine_steps=self.horizon_steps, floor_enabled=False, plan_enabled=False,
                                   solver="ipopt")

    def interval_lengths(self) -> tuple[float, ...]:
        """dt_0 .. dt_{N-1} of the horizon grid (s)."""
        n_fine = self.fine_steps
        return (self.step_s,) * n_fine + (self.coarse_step_s,) * (self.horizon_steps - n_fine)

    @property
    def preview_s(self) -> float:
        return float(sum(self.interval_lengths()))


DEFAULT_DEM_FILE = "jacksboro_fault_dem.tif"
# Default 2.7 km path over the bundled DEM (lon, lat pairs in EPSG:4326), see config/README.md.
DEFAULT_WAYPOINTS = (-84.1585, 36.603, -84.18750668, 36.596293504)


@dataclass(frozen=True)
class TerrainParams:
    """Terrain model of paper section 2.2: DEM, horizontal path, sample count M, series order n."""

    SECTION = "terrain"
    dem_file: str = param(
        DEFAULT_DEM_FILE,
        "DEM file (GeoTIFF, .asc, .npz); relative names resolve against the params file's folder, then "
        'config/')
    # Flat list x0, y0, x1, y1, ... in the DEM's coordinate reference system (ROS parameters have no
    # nested arrays). Geographic DEMs take lon, lat in degrees.
    waypoints: tuple = param(
        DEFAULT_WAYPOINTS,
        "horizontal path: flat list x0, y0, x1, y1, ... in the DEM's CRS (lon, lat for geographic DEMs)")
    num_samples: int = param(31, 'M: DEM samples along the path for the fit, eq (11)', lo=2, hi=100000)
    order: int = param(31, 'n: order of the cosine series, eq (10)', lo=0, hi=1000)
    check_spacing_m: float = param(
        5.0,
        'spacing of the dense fit check against the DEM (m), > 0',
        lo=0.0, hi=100000.0)
    # Clearance floor (floor.py): the true DEM along the path every floor_spacing_m, each sample the
    # maximum over +-floor_spacing_m along the path and +-floor_corridor_m across it.
    floor_spacing_m: float = param(
        5.0,
        'spacing of the clearance-floor samples along the path (m), > 0',
        lo=0.0, hi=100000.0)
    floor_corridor_m: float = param(
        10.0,
        'half-width across the path over which each floor sample takes the DEM maximum (m)',
        lo=0.0, hi=100000.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "waypoints", tuple(float(v) for v in self.waypoints))
        if len(self.waypoints) % 2 or len(self.waypoints) < 4:
            raise ConfigError(
                "terrain.waypoints must hold at least two x, y pairs (an even count >= 4), "
                f"got {len(self.waypoints)} values")
        if not all(math.isfinite(v) for v in self.waypoints):
            raise ConfigError(f"terrain.waypoints must be finite, got {self.waypoints}")
        if self.num_samples < 2:
            raise ConfigError(f"terrain.num_samples must be >= 2, got {self.num_samples}")
        if self.order < 0:
            raise ConfigError(f"terrain.order must be >= 0, got {self.order}")
        _positive(self, "check_spacing_m", "floor_spacing_m")
        if not (math.isfinite(self.floor_corridor_m) and self.floor_corridor_m >= 0):
            raise ConfigError(f"terrain.floor_corridor_m must be finite and >= 0, got {self.floor_corridor_m!r}")
        if not self.dem_file:
            raise ConfigError("terrain.dem_file must not be empty")

    def waypoint_array(self):
        import numpy as np

        return np.asarray(self.waypoints, dtype=float).reshape(-1, 2)

    def resolved_dem_file(self, base: Path | None = None) -> Path:
        """Absolute DEM path: as given if absolute, else relative to `base`, else the config dir."""
        p = Path(os.path.expanduser(self.dem_file))
        if p.is_absolute():
            return p
        if base is not None and (base / p).exists():
            return base / p
        return config_dir() / p


@dataclass(frozen=True)
class SimParams:
    """Closed-loop simulator. The initial state is [0, h_t(0) + clearance, speed, path angle]."""

    SECTION = "sim"
    substeps: int = param(10, 'RK4 sub-steps of the simulator per guidance interval', lo=1, hi=100000)
    initial_speed_mps: float = param(25.0, 'initial V_T (m/s), > 0', lo=0.0, hi=200.0)
    initial_flight_path_rad: float = param(0.0, 'initial flight-path angle gamma (rad)', lo=-1.57, hi=1.57)
    initial_altitude_offset_m: float = param(
        0.0,
        'initial altitude above h_t(0) + h_c (m)',
        lo=-10000.0, hi=10000.0)
    max_time_s: float = param(600.0, 'safety stop of a run (s of sim time), > 0', lo=0.0, hi=10000000.0)
    # Vehicle model the simulator flies: the paper's point mass (eq 16-19) or the longitudinal truth
    # model (eq 1-8, core/longitudinal.py) with attitude hold, thrust allocation, wind and noise.
    model: str = param("point_mass", "vehicle model the simulator flies: point_mass (eq 16-19) or "
                       "longitudinal (eq 1-8 truth model with attitude hold, allocation, wind)")

    MODELS = ("point_mass", "longitudinal")

    def __post_init__(self) -> None:
        if self.model not in self.MODELS:
            raise ConfigError(f"sim.model must be one of {self.MODELS}, got {self.model!r}")
        if self.substeps < 1:
            raise ConfigError(f"sim.substeps must be >= 1, got {self.substeps}")
        _positive(self, "initial_speed_mps", "max_time_s")
        for name in ("initial_flight_path_rad", "initial_altitude_offset_m"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"sim.{name} must be finite")


@dataclass(frozen=True)
class AeroParams:
    """Airframe and aerodynamic model of the longitudinal truth model (core/aero.py, eq 7-8).

    Coefficient model (stability axes, qhat = q c / (2 V_T)):
      C_L = C_L0 + C_La alpha + C_Lq qhat + C_Lde delta_e
      C_D = C_D0 + K C_L^2                     (C_D0 is calibrated, not a parameter)
      C_m = C_m0 + C_ma alpha + C_mq qhat + C_mde delta_e
    Pitching moment M_y = qbar S c C_m + front_rotor_arm_m T_F. The default arm is 0 (front-rotor
    thrust line through the CG, an assumption): with these derivatives the elevator's own lift
    (C_Lde / C_mde = 0.72 c) would cancel l_F / (0.72 c) of every change of T_F, 80 % at l_F = 0.25 m.
    Derivatives: the Aerosonde small UAV of Beard & McLain, "Small Unmanned Aircraft" (2012), App. E;
    geometry scaled from it to m = 18.7 kg at the same wing loading (see README "Truth model"). The
    trim angle of attack, trim elevator and C_D0 follow from Table 1 (D_bar, L_bar at V_bar).
    """

    SECTION = "aero"
    air_density_kgpm3: float = param(1.225, 'air density rho (kg/m^3), > 0', lo=0.0, hi=10.0)
    wing_area_m2: float = param(0.762, 'wing reference area S (m^2), > 0', lo=0.0, hi=100.0)
    mean_chord_m: float = param(0.2236, 'mean aerodynamic chord c (m), > 0', lo=0.0, hi=10.0)
    pitch_inertia_kgm2: float = param(2.18, 'pitch moment of inertia J_y (kg m^2), > 0', lo=0.0, hi=1000.0)
    lift_zero: float = param(0.28, 'C_L0, lift coefficient at zero alpha', lo=-10.0, hi=10.0)
    lift_slope_per_rad: float = param(3.45, 'C_La, lift-curve slope (1/rad), > 0', lo=0.0, hi=100.0)
    lift_pitch_rate: float = param(0.0, 'C_Lq, lift per non-dimensional pitch rate', lo=-100.0, hi=100.0)
    lift_elevator_per_rad: float = param(-0.36,
        'C_Lde, lift per elevator deflection (1/rad)', lo=-100.0, hi=100.0)
    induced_drag_factor: float = param(0.0232, 'K in C_D = C_D0 + K C_L^2, >= 0', lo=0.0, hi=10.0)
    moment_zero: float = param(-0.02338, 'C_m0, pitching moment at zero alpha', lo=-10.0, hi=10.0)
    moment_slope_per_rad: float = param(-0.38, 'C_ma, pitching moment slope (1/rad)', lo=-100.0, hi=100.0)
    moment_pitch_rate: float = param(-3.6, 'C_mq, pitch damping derivative', lo=-1000.0, hi=1000.0)
    moment_elevator_per_rad: float = param(-0.5,
        'C_mde, elevator effectiveness (1/rad), non-zero', lo=-100.0, hi=100.0)
    front_rotor_arm_m: float = param(0.0, 'front-rotor thrust arm ahead of the CG (m)', lo=-10.0, hi=10.0)

    def __post_init__(self) -> None:
        _positive(self, "air_density_kgpm3", "wing_area_m2", "mean_chord_m", "pitch_inertia_kgm2",
                  "lift_slope_per_rad")
        for f_ in fields(self):
            if not math.isfinite(getattr(self, f_.name)):
                raise ConfigError(f"aero.{f_.name} must be finite, got {getattr(self, f_.name)!r}")
        if self.induced_drag_factor < 0:
            raise ConfigError(f"aero.induced_drag_factor must be >= 0, got {self.induced_drag_factor}")
        if self.moment_elevator_per_rad == 0:
            raise ConfigError("aero.moment_elevator_per_rad must be non-zero (the elevator holds the attitude)")


@dataclass(frozen=True)
class TruthParams:
    """Attitude hold, actuators, wind and sensor noise of the truth model (core/longitudinal.py,
    core/wind.py). Used when sim.model = "longitudinal".

    Pitch hold: PID on theta - theta_hold with rate damping; gains by pole placement at trim so the
    pitch loop has poles s^2 + 2 zeta w s + w^2 and s + p_i (w = pitch_bandwidth_radps,
    zeta = pitch_damping, p_i = pitch_integral_radps), scheduled with 1 / dynamic pressure.
    Turbulence: Dryden, MIL-F-8785C low-altitude scale lengths and intensities from the wind speed at
    6 m (20 ft) `turbulence_w20_mps` (light 7.7, moderate 15.4, severe 23.2 m/s; 0 = off) at height
    `turbulence_height_m` above ground, as a frozen field along p_x sampled every `turbulence_grid_m`.
    """

    SECTION = "truth"
    pitch_offset_rad: float = param(0.0, 'theta_hold - trim pitch angle (rad)', lo=-1.0, hi=1.0)
    pitch_bandwidth_radps: float = param(8.0, 'pitch-hold natural frequency (rad/s), > 0', lo=0.0, hi=1000.0)
    pitch_damping: float = param(0.8, 'pitch-hold damping ratio, > 0', lo=0.0, hi=10.0)
    pitch_integral_radps: float = param(2.0, 'pitch-hold integral pole (rad/s), > 0', lo=0.0, hi=1000.0)
    alpha_feedforward: bool = param(True, 'elevator feed-forward at the air-data alpha (theta_hold - gamma)')
    elevator_limit_rad: float = param(0.4363, 'elevator deflection limit (rad), > 0', lo=0.0, hi=1.57)
    elevator_time_constant_s: float = param(0.05, 'elevator servo time constant (s), > 0', lo=0.0, hi=10.0)
    rotor_time_constant_s: float = param(0.1, 'rotor thrust first-order lag (s), > 0', lo=0.0, hi=10.0)
    headwind_mps: float = param(0.0, 'steady headwind (m/s); negative = tailwind', lo=-50.0, hi=50.0)
    turbulence_w20_mps: float = param(0.0,
        'Dryden intensity: wind speed at 6 m (m/s); 0 = off, 7.7 light', lo=0.0, hi=50.0)
    turbulence_height_m: float = param(30.0,
        'height of the Dryden scale lengths and intensities (m), (0, 304.8]', lo=0.0, hi=304.8)
    turbulence_grid_m: float = param(1.0,
        'spacing of the frozen turbulence field along p_x (m), > 0', lo=0.0, hi=100.0)
    seed: int = param(0, 'seed of turbulence and state noise, >= 0', lo=0, hi=2147483647)
    noise_downrange_m: float = param(0.0, 'std dev of the noise on the published p_x (m)', lo=0.0, hi=1000.0)
    noise_altitude_m: float = param(0.0, 'std dev of the noise on the published h (m)', lo=0.0, hi=1000.0)
    noise_speed_mps: float = param(0.0, 'std dev of the noise on the published V_T (m/s)', lo=0.0, hi=100.0)
    noise_flight_path_rad: float = param(0.0,
        'std dev of the noise on the published gamma (rad)', lo=0.0, hi=1.0)

    def __post_init__(self) -> None:
        _positive(self, "pitch_bandwidth_radps", "pitch_damping", "pitch_integral_radps",
                  "elevator_limit_rad", "elevator_time_constant_s", "rotor_time_constant_s",
                  "turbulence_grid_m")
        for name in ("pitch_offset_rad", "headwind_mps"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"truth.{name} must be finite, got {getattr(self, name)!r}")
        for name in ("turbulence_w20_mps", "noise_downrange_m", "noise_altitude_m", "noise_speed_mps",
                     "noise_flight_path_rad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"truth.{name} must be finite and >= 0, got {v!r}")
        if not 0 < self.turbulence_height_m <= 304.8:
            raise ConfigError("truth.turbulence_height_m must be in (0, 304.8] m (the low-altitude "
                              f"Dryden model, below 1000 ft), got {self.turbulence_height_m!r}")
        if self.seed < 0:
            raise ConfigError(f"truth.seed must be >= 0, got {self.seed}")


SECTIONS = {cls.SECTION: cls for cls in (VehicleParams, GuidanceParams, TerrainParams, SimParams,
                                         AeroParams, TruthParams)}


def _check_type(cls: type, name: str, value: Any, where: str) -> Any:
    default = getattr(cls(), name) if name != "waypoints" else DEFAULT_WAYPOINTS
    qual = f"{cls.SECTION}.{name}"
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, float)
        if not ok and isinstance(value, int) and not isinstance(value, bool):
            raise ConfigError(f"{where}: {qual} must be a float (write {value}.0, not {value})")
    elif isinstance(default, str):
        ok = isinstance(value, str)
    elif isinstance(default, tuple):
        ok = isinstance(value, (list, tuple)) and all(isinstance(v, float) for v in value)
        if not ok:
            raise ConfigError(f"{where}: {qual} must be a list of floats (write 1.0, not 1), got {value!r}")
    else:  # pragma: no cover - every field has a typed default
        ok = True
    if not ok:
        raise ConfigError(
            f"{where}: {qual} must be {type(default).__name__}, got {type(value).__name__} {value!r}")
    return tuple(value) if isinstance(default, tuple) else value


def section_from_flat(cls: type, values: Mapping[str, Any], where: str = "parameters"):
    """Build section dataclass `cls` from {field: value}; unknown or mistyped fields are errors."""
    names = {f.name for f in fields(cls)}
    kwargs = {}
    for key, value in values.items():
        if key not in names:
            raise ConfigError(f"{where}: unknown parameter {cls.SECTION}.{key} "
                              f"(known: {', '.join(sorted(names))})")
        kwargs[key] = _check_type(cls, key, value, where)
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


@dataclass(frozen=True)
class Config:
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    guidance: GuidanceParams = field(default_factory=GuidanceParams)
    terrain: TerrainParams = field(default_factory=TerrainParams)
    sim: SimParams = field(default_factory=SimParams)
    base_dir: Path | None = None  # directory relative file names are resolved against
    aero: AeroParams = field(default_factory=AeroParams)
    truth: TruthParams = field(default_factory=TruthParams)

    @classmethod
    def from_flat(cls, flat: Mapping[str, Any], where: str = "parameters",
                  base_dir: Path | None = None) -> "Config":
        grouped: dict[str, dict[str, Any]] = {name: {} for name in SECTIONS}
        for key, value in flat.items():
            section, _, name = key.partition(".")
            if section not in SECTIONS or not name:
                raise ConfigError(f"{where}: unknown parameter {key!r} "
                                  f"(sections: {', '.join(SECTIONS)})")
            grouped[section][name] = value
        built = {s: section_from_flat(SECTIONS[s], grouped[s], where) for s in SECTIONS}
        return cls(base_dir=base_dir, **built)

    def replace(self, **changes) -> "Config":
        return dataclasses.replace(self, **changes)

    def dem_path(self) -> Path:
        return self.terrain.resolved_dem_file(self.base_dir)


def _flatten(prefix: str, tree: Mapping[str, Any], out: dict[str, Any], where: str) -> None:
    for key, value in tree.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            _flatten(name, value, out, where)
        else:
            out[name] = value


def read_yaml(path, what: str, error: type = ConfigError):
    """The YAML document of a file; `error` (naming the file and `what` it is) if unreadable or not YAML."""
    import yaml

    try:
        return yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {exc}") from None


def read_params_file(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Read a ROS 2 params file into {node key: {dotted parameter: value}}."""
    path = Path(path)
    doc = read_yaml(path, "parameter file")
    if doc is None:
        return {}
    if not isinstance(doc, Mapping):
        raise ConfigError(f"{path}: expected a mapping of node names to 'ros__parameters'")
    result: dict[str, dict[str, Any]] = {}
    for node, body in doc.items():
        if not isinstance(body, Mapping) or set(body) != {"ros__parameters"}:
            raise ConfigError(f"{path}: entry {node!r} must hold exactly one key 'ros__parameters'")
        flat: dict[str, Any] = {}
        _flatten("", body["ros__parameters"] or {}, flat, str(path))
        result[str(node)] = flat
    return result


# Keys that ROS nodes use for themselves and the core ignores.
ROS_ONLY_PREFIXES = ("use_sim_time", "ros.", "node.", "qos_overrides.")


def load_config(paths: list[str | os.PathLike] | tuple = ()) -> Config:
    """Merge the parameters of every node entry of every file (later wins) over the defaults.

    Only parameters of the core sections are taken; node-specific ROS keys (see ROS_ONLY_PREFIXES
    and `node.*`) are ignored here and validated by the nodes themselves.
    """
    flat: dict[str, Any] = {}
    origin: dict[str, str] = {}
    base_dir = None
    for p in paths:
        for _node, params in read_params_file(p).items():
            for key, value in params.items():
                if key.startswith(ROS_ONLY_PREFIXES) or key == "use_sim_time":
                    continue
                flat[key] = value
                origin[key] = str(p)
        base_dir = Path(p).resolve().parent
    where = ", ".join(str(p) for p in paths) or "defaults"
    # Validate section by section so the message names the file that set the bad value.
    for key in flat:
        section = key.partition(".")[0]
        if section not in SECTIONS:
            raise ConfigError(f"{origin[key]}: unknown parameter {key!r} "
                              f"(sections: {', '.join(SECTIONS)}, or node.* for node settings)")
    return Config.from_flat(flat, where=where, base_dir=base_dir)


def config_dir() -> Path:
    """Directory holding the bundled config and DEM.

    Order: $TFNMPC_CONFIG_DIR, the source tree's `config/`, then `<prefix>/share/tfnmpc_ros/config`
    (pip install / colcon install).
    """
    env = os.environ.get("TFNMPC_CONFIG_DIR")
    if env:
        return Path(env)
    src = Path(__file__).resolve().parents[2] / "config"
    if (src / DEFAULT_DEM_FILE).exists():
        return src
    for prefix in [sys.prefix, *os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)]:
        cand = Path(prefix) / "share" / "tfnmpc_ros" / "config"
        if (cand / DEFAULT_DEM_FILE).exists():
            return cand
    return src
