"""The whole configuration: one frozen section per concern, merged from ROS 2 params files.

Files use the ROS 2 params-file layout (`<node or /**>: ros__parameters: {...}`) so the same files drive
the ROS nodes and the ROS-free `tfnmpc` command. Parameter names are `<section>.<field>`, e.g.
`guidance.horizon_steps`.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

from .base import ConfigError, closest_name, range_problem, read_yaml
from .guidance import GuidanceParams
from .sensing import EstimatorParams, RangeParams
from .sim import SimParams
from .terrain import DEFAULT_WAYPOINTS, TerrainParams
from .vehicle import AeroParams, TruthParams, VehicleParams

SECTIONS = {cls.SECTION: cls for cls in (VehicleParams, GuidanceParams, TerrainParams, SimParams,
                                         AeroParams, TruthParams, RangeParams, EstimatorParams)}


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


def section_from_flat(cls: type, values: Mapping[str, Any], where: str = "parameters",
                      origins: Mapping[str, str] | None = None):
    """Build section dataclass `cls` from {field: value}; unknown, mistyped or out-of-range fields are
    errors naming the file that set them (`origins` {field: file}, else `where`)."""
    names = {f.name for f in fields(cls)}
    kwargs = {}
    for key, value in values.items():
        origin = (origins or {}).get(key, where)
        if key not in names:
            hint = closest_name(f"{cls.SECTION}.{key}", [f"{cls.SECTION}.{n}" for n in names])
            raise ConfigError(f"{origin}: unknown parameter {cls.SECTION}.{key}"
                              + (hint or f" (known: {', '.join(sorted(names))})"))
        kwargs[key] = _check_type(cls, key, value, origin)
        why = range_problem(cls, key, kwargs[key])
        if why:
            raise ConfigError(f"{origin}: {why}")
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
    range: RangeParams = field(default_factory=RangeParams)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)

    @classmethod
    def from_flat(cls, flat: Mapping[str, Any], where: str = "parameters",
                  base_dir: Path | None = None, origins: Mapping[str, str] | None = None) -> "Config":
        """The Config of {section.field: value}; errors name the file of the key (`origins`) or `where`."""
        grouped: dict[str, dict[str, Any]] = {name: {} for name in SECTIONS}
        for key, value in flat.items():
            section, _, name = key.partition(".")
            if section not in SECTIONS or not name:
                raise ConfigError(f"{(origins or {}).get(key, where)}: unknown parameter {key!r}" + (
                    closest_name(key, known_names()) or f" (sections: {', '.join(SECTIONS)}, or node.* for node "
                                                        "settings)"))
            grouped[section][name] = value
        built = {s: section_from_flat(SECTIONS[s], grouped[s], where,
                                      {k.partition(".")[2]: f for k, f in (origins or {}).items()
                                       if k.startswith(s + ".")})
                 for s in SECTIONS}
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
    return Config.from_flat(flat, where=where, base_dir=base_dir, origins=origin)


def known_names() -> list[str]:
    """Every core parameter name, section.field."""
    return [f"{s}.{f.name}" for s, cls in SECTIONS.items() for f in fields(cls)]
