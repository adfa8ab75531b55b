"""Closed-loop simulator settings: initial state, sub-steps and which vehicle model is flown."""

from __future__ import annotations

from dataclasses import dataclass

from .base import ConfigError, check_declared, param


@dataclass(frozen=True)
class SimParams:
    """Closed-loop simulator. The initial state is [0, h_t(0) + clearance, speed, path angle]."""

    SECTION = "sim"
    substeps: int = param(10, 'RK4 sub-steps of the simulator per guidance interval', lo=1, hi=100000)
    initial_speed_mps: float = param(25.0, 'initial V_T (m/s), > 0', lo=0.0, hi=200.0, lo_open=True)
    initial_flight_path_rad: float = param(0.0, 'initial flight-path angle gamma (rad)', lo=-1.57, hi=1.57)
    initial_altitude_offset_m: float = param(
        0.0,
        'initial altitude above h_t(0) + h_c (m)',
        lo=-10000.0, hi=10000.0)
    max_time_s: float = param(600.0, 'safety stop of a run (s of sim time), > 0', lo=0.0, hi=10000000.0, lo_open=True)
    # Vehicle model the simulator flies: the paper's point mass (eq 16-19) or the longitudinal truth
    # model (eq 1-8, core/vehicle/longitudinal.py) with attitude hold, thrust allocation, wind and noise.
    model: str = param("point_mass", "vehicle model the simulator flies: point_mass (eq 16-19) or "
                       "longitudinal (eq 1-8 truth model with attitude hold, allocation, wind)")

    MODELS = ("point_mass", "longitudinal")

    def __post_init__(self) -> None:
        check_declared(self)
        if self.model not in self.MODELS:
            raise ConfigError(f"sim.model must be one of {self.MODELS}, got {self.model!r}")
