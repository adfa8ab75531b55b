"""What every settings section shares: the error type, the one-definition field helper `param`, the
YAML reader and where the bundled config lives.

Types are strict, as in ROS: a float field must be written as a float (`5.0`, not `5`), so a file that
loads here also loads in a node.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import field, fields
from pathlib import Path
from typing import Any

# The bundled DEM: config_dir() looks for it to find the config folder.
DEFAULT_DEM_FILE = "jacksboro_fault_dem.tif"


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


def read_yaml(path, what: str, error: type = ConfigError):
    """The YAML document of a file; `error` (naming the file and `what` it is) if unreadable or not YAML."""
    import yaml

    try:
        return yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise error(f"{path}: cannot read {what}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {exc}") from None


def config_dir() -> Path:
    """Directory holding the bundled config and DEM.

    Order: $TFNMPC_CONFIG_DIR, the source tree's `config/`, then `<prefix>/share/tfnmpc_ros/config`
    (pip install / colcon install).
    """
    env = os.environ.get("TFNMPC_CONFIG_DIR")
    if env:
        return Path(env)
    src = Path(__file__).resolve().parents[3] / "config"
    if (src / DEFAULT_DEM_FILE).exists():
        return src
    for prefix in [sys.prefix, *os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)]:
        cand = Path(prefix) / "share" / "tfnmpc_ros" / "config"
        if (cand / DEFAULT_DEM_FILE).exists():
            return cand
    return src
