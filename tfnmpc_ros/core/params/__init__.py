"""Every tunable value of tfnmpc_ros, defined once, in frozen validated dataclasses.

Defaults are the paper's Table 1 (vehicle) and Table 2 (guidance) plus this package's own extensions;
YAML files in `config/` only override them. One module per concern: `vehicle` (Table 1, aerodynamics,
truth model), `guidance` (Table 2, terrain safety, solvers), `terrain` (DEM, path, fit, floor), `sim`
(closed-loop simulator), `sensing` (the range sensor and the terrain estimator); `config` merges them
from ROS 2 params files; `base` holds the shared helpers.

May import: the standard library and PyYAML only. Every other package may import this one.
"""

from .base import DEFAULT_DEM_FILE, ConfigError, check_declared, closest_name, config_dir, describe, param, read_yaml
from .config import ROS_ONLY_PREFIXES, SECTIONS, Config, load_config, read_params_file, section_from_flat
from .guidance import GuidanceParams
from .sensing import EstimatorParams, RangeParams
from .sim import SimParams
from .terrain import DEFAULT_WAYPOINTS, TerrainParams
from .vehicle import AeroParams, TruthParams, VehicleParams

__all__ = [
    "ConfigError", "VehicleParams", "GuidanceParams", "TerrainParams", "SimParams", "AeroParams",
    "TruthParams", "RangeParams", "EstimatorParams",
    "Config", "config_dir", "load_config", "read_params_file", "read_yaml", "describe",
    "param", "check_declared", "closest_name", "section_from_flat", "SECTIONS", "ROS_ONLY_PREFIXES",
    "DEFAULT_DEM_FILE", "DEFAULT_WAYPOINTS",
]
