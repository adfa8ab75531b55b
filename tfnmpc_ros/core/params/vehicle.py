"""Vehicle settings: the paper's Table 1, the airframe's aerodynamics and the truth model's attitude
hold, actuators, wind and noise."""

from __future__ import annotations

from dataclasses import dataclass

from .base import ConfigError, check_declared, param


@dataclass(frozen=True)
class VehicleParams:
    """Table 1 of the paper. Thrust limits feed the input bounds of eq (26)-(27)."""

    SECTION = "vehicle"
    mass_kg: float = param(18.7, 'vehicle mass m (kg), Table 1', lo=0.0, hi=10000.0, lo_open=True)
    nominal_speed_mps: float = param(25.0, 'nominal true airspeed V_bar_T (m/s), Table 1', lo=0.0, hi=200.0,
        lo_open=True)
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
        lo=0.0, hi=200.0, lo_open=True)
    # The paper gives no upper speed; a real airframe has one (structure, rotor advance ratio). 30 m/s is
    # 1.2 V_bar, where the held-attitude window is +2.9 .. +4.8 deg (docs/envelope.md): without a bound
    # the envelope guidance buys climb with speed alone (measured: 40 m/s on the reversed ridge).
    max_speed_mps: float = param(
        30.0,
        'maximum true airspeed V_T,max (m/s) of the envelope guidance (soft, like V_min); must be > '
        'min_speed_mps', lo=0.0, hi=400.0)
    gravity_mps2: float = param(9.81, 'gravitational acceleration g (m/s^2)', lo=0.0, hi=100.0, lo_open=True)

    def __post_init__(self) -> None:
        check_declared(self)
        for lo, hi in (("rear_thrust_min_n", "rear_thrust_max_n"),
                       ("front_thrust_min_n", "front_thrust_max_n")):
            if not getattr(self, lo) < getattr(self, hi):
                raise ConfigError(f"vehicle.{lo} ({getattr(self, lo)}) must be < vehicle.{hi} ({getattr(self, hi)})")
        if self.min_speed_mps > self.nominal_speed_mps:
            raise ConfigError(
                f"vehicle.min_speed_mps ({self.min_speed_mps}) exceeds "
                f"vehicle.nominal_speed_mps ({self.nominal_speed_mps})")
        if not self.max_speed_mps > self.min_speed_mps:
            raise ConfigError(
                f"vehicle.max_speed_mps ({self.max_speed_mps}) must exceed "
                f"vehicle.min_speed_mps ({self.min_speed_mps})")


@dataclass(frozen=True)
class AeroParams:
    """Airframe and aerodynamic model of the longitudinal truth model (core/vehicle/aero.py, eq 7-8).

    Coefficient model (stability axes, qhat = q c / (2 V_T)):
      C_L = C_L0 + C_La alpha + C_Lq qhat + C_Lde delta_e
      C_D = C_D0 + K C_L^2                     (C_D0 is calibrated, not a parameter)
      C_m = C_m0 + C_ma alpha + C_mq qhat + C_mde delta_e
    Elevator sign (delta_e + = trailing edge down = nose down): the elevator is on the aft tail, so a
    positive deflection adds tail lift behind the CG and pitches the nose down, C_Lde > 0 with
    C_mde < 0; the tail lift acts -C_mde / C_Lde = 1.39 c aft of the CG.
    Pitching moment M_y = qbar S c C_m + l_F T_F with l_F = front_rotor_arm_m: the distance along the
    body x axis from the CG forward to the front rotors' (vertical) thrust line, so T_F pitches the nose
    up for l_F > 0. Default 0: the front rotors' thrust line through the CG (an assumption, as the
    paper's eq (3) has no rotor moment; no geometry of the airframe is published). With an arm the
    elevator that balances l_F T_F adds its own lift to T_F's: l_F / (1.39 c) of every change of T_F
    (80 % more at l_F = 0.25 m); a negative arm (rotors behind the CG) takes as much away.
    Derivatives: the Aerosonde small UAV of Beard & McLain, "Small Unmanned Aircraft" (2012), App. E
    (C_Lde with the aft tail's sign: the magnitude of that table's value);
    geometry scaled from it to m = 18.7 kg at the same wing loading (see docs/truth-model.md). The
    trim angle of attack, trim elevator and C_D0 follow from Table 1 (D_bar, L_bar at V_bar).
    """

    SECTION = "aero"
    air_density_kgpm3: float = param(1.225, 'air density rho (kg/m^3), > 0', lo=0.0, hi=10.0, lo_open=True)
    wing_area_m2: float = param(0.762, 'wing reference area S (m^2), > 0', lo=0.0, hi=100.0, lo_open=True)
    mean_chord_m: float = param(0.2236, 'mean aerodynamic chord c (m), > 0', lo=0.0, hi=10.0, lo_open=True)
    pitch_inertia_kgm2: float = param(2.18, 'pitch moment of inertia J_y (kg m^2), > 0', lo=0.0, hi=1000.0,
        lo_open=True)
    lift_zero: float = param(0.28, 'C_L0, lift coefficient at zero alpha', lo=-10.0, hi=10.0)
    lift_slope_per_rad: float = param(3.45, 'C_La, lift-curve slope (1/rad), > 0', lo=0.0, hi=100.0, lo_open=True)
    lift_pitch_rate: float = param(0.0, 'C_Lq, lift per non-dimensional pitch rate', lo=-100.0, hi=100.0)
    lift_elevator_per_rad: float = param(0.36,
        'C_Lde, lift per elevator deflection (1/rad; > 0 for an aft tail with + = nose down)', lo=-100.0, hi=100.0)
    induced_drag_factor: float = param(0.0232, 'K in C_D = C_D0 + K C_L^2, >= 0', lo=0.0, hi=10.0)
    moment_zero: float = param(-0.02338, 'C_m0, pitching moment at zero alpha', lo=-10.0, hi=10.0)
    moment_slope_per_rad: float = param(-0.38, 'C_ma, pitching moment slope (1/rad)', lo=-100.0, hi=100.0)
    moment_pitch_rate: float = param(-3.6, 'C_mq, pitch damping derivative', lo=-1000.0, hi=1000.0)
    moment_elevator_per_rad: float = param(-0.5,
        'C_mde, elevator effectiveness (1/rad), non-zero', lo=-100.0, hi=100.0)
    front_rotor_arm_m: float = param(0.0, 'l_F: distance (m) from the CG forward to the front rotors\' thrust '
                                     'line (M_y += l_F T_F); 0 = thrust line through the CG', lo=-10.0, hi=10.0)
    # The linear lift model above holds only below stall. 15 deg is an assumption for a small UAV wing
    # (Beard & McLain blend to flat-plate lift from 0.47 rad); the guidance keeps |alpha| below it.
    stall_alpha_rad: float = param(0.26, 'angle of attack (rad) of stall, |alpha| above it is outside the '
                                   'lift model; the envelope guidance keeps a margin below it', lo=0.0, hi=1.0)

    def __post_init__(self) -> None:
        check_declared(self)
        if self.moment_elevator_per_rad == 0:
            raise ConfigError("aero.moment_elevator_per_rad must be non-zero (the elevator holds the attitude)")


@dataclass(frozen=True)
class TruthParams:
    """Attitude hold, actuators, wind and sensor noise of the truth model (core/vehicle/longitudinal.py,
    core/vehicle/wind.py). Used when sim.model = "longitudinal". The ground_* settings (the true ground,
    core/terrain/ground.py) apply to every vehicle model.

    Pitch hold: PID on theta - theta_hold with rate damping; gains by pole placement at trim so the
    pitch loop has poles s^2 + 2 zeta w s + w^2 and s + p_i (w = pitch_bandwidth_radps,
    zeta = pitch_damping, p_i = pitch_integral_radps), scheduled with 1 / dynamic pressure.
    Turbulence: Dryden, MIL-F-8785C low-altitude scale lengths and intensities from the wind speed at
    6 m (20 ft) `turbulence_w20_mps` (light 7.7, moderate 15.4, severe 23.2 m/s; 0 = off) at height
    `turbulence_height_m` above ground, as a frozen field along p_x sampled every `turbulence_grid_m`.
    """

    SECTION = "truth"
    pitch_offset_rad: float = param(0.0, 'theta_hold - trim pitch angle (rad)', lo=-1.0, hi=1.0)
    pitch_bandwidth_radps: float = param(8.0, 'pitch-hold natural frequency (rad/s), > 0', lo=0.0, hi=1000.0,
        lo_open=True)
    pitch_damping: float = param(0.8, 'pitch-hold damping ratio, > 0', lo=0.0, hi=10.0, lo_open=True)
    pitch_integral_radps: float = param(2.0, 'pitch-hold integral pole (rad/s), > 0', lo=0.0, hi=1000.0, lo_open=True)
    alpha_feedforward: bool = param(True, 'elevator feed-forward at the air-data alpha (theta_hold - gamma)')
    elevator_limit_rad: float = param(0.4363, 'elevator deflection limit (rad), > 0', lo=0.0, hi=1.57, lo_open=True)
    elevator_time_constant_s: float = param(0.05, 'elevator servo time constant (s), > 0', lo=0.0, hi=10.0,
        lo_open=True)
    rotor_time_constant_s: float = param(0.1, 'rotor thrust first-order lag (s), > 0', lo=0.0, hi=10.0, lo_open=True)
    headwind_mps: float = param(0.0, 'steady headwind (m/s); negative = tailwind', lo=-50.0, hi=50.0)
    turbulence_w20_mps: float = param(0.0,
        'Dryden intensity: wind speed at 6 m (m/s); 0 = off, 7.7 light', lo=0.0, hi=50.0)
    turbulence_height_m: float = param(30.0,
        'height of the Dryden scale lengths and intensities (m), (0, 304.8]', lo=0.0, hi=304.8, lo_open=True)
    turbulence_grid_m: float = param(1.0,
        'spacing of the frozen turbulence field along p_x (m), > 0', lo=0.0, hi=100.0, lo_open=True)
    seed: int = param(0, 'seed of turbulence and state noise, >= 0', lo=0, hi=2147483647)
    noise_downrange_m: float = param(0.0, 'std dev of the noise on the published p_x (m)', lo=0.0, hi=1000.0)
    noise_altitude_m: float = param(0.0, 'std dev of the noise on the published h (m)', lo=0.0, hi=1000.0)
    noise_speed_mps: float = param(0.0, 'std dev of the noise on the published V_T (m/s)', lo=0.0, hi=100.0)
    noise_flight_path_rad: float = param(0.0,
        'std dev of the noise on the published gamma (rad)', lo=0.0, hi=1.0)
    # The true ground (core/terrain/ground.py), in every simulator: the DEM (or ground_dem_file) plus a
    # bias, a correlated error field and patches. All off: the vehicle flies over the DEM itself.
    ground_bias_m: float = param(0.0, 'true ground minus the DEM: a constant offset (m)', lo=-1000.0, hi=1000.0)
    ground_error_sigma_m: float = param(0.0,
        'RMS (m) of a spatially correlated error field of the DEM (exponential covariance); 0 = none',
        lo=0.0, hi=1000.0)
    ground_error_correlation_m: float = param(300.0,
        'correlation length (m) of the error field, > 0', lo=0.0, lo_open=True, hi=1000000.0)
    ground_patch_height_m: float = param(0.0,
        'height (m) of the canopy or obstacle patches the DEM misses (negative: pits); 0 = none',
        lo=-1000.0, hi=1000.0)
    ground_patch_size_m: float = param(40.0, 'diameter (m) of each patch, > 0', lo=0.0, lo_open=True, hi=100000.0)
    ground_patch_share: float = param(0.0,
        'share of the area covered by patches, in [0, 0.9]', lo=0.0, hi=0.9)
    ground_seed: int = param(0, 'seed of the error field and the patches, >= 0', lo=0, hi=2147483647)
    ground_dem_file: str = param(
        '', "a second DEM (same CRS as terrain.dem_file) as the true ground, e.g. a lidar DEM of the area; "
            "relative names resolve like terrain.dem_file; empty: the guidance's DEM")

    def __post_init__(self) -> None:
        check_declared(self)

    @property
    def ground_model(self) -> bool:
        """Whether the true ground differs from the guidance's DEM (any truth.ground_* setting on)."""
        patches = self.ground_patch_height_m != 0.0 and self.ground_patch_share > 0.0
        return bool(self.ground_bias_m != 0.0 or self.ground_error_sigma_m > 0.0 or patches
                    or self.ground_dem_file)
