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


def param(default, description: str, lo=None, hi=None, dynamic: bool = False, lo_open: bool = False,
          hi_open: bool = False):
    """A dataclass field with its ROS parameter description: the one definition of a parameter.

    lo, hi: the range of a number, enforced for every way a section is made (params files, ROS nodes,
    code: `check_declared` in each section's validation) and shown by `ros2 param describe`; inclusive
    unless lo_open / hi_open (a strict bound such as "> 0": the ROS descriptor, which knows only closed
    ranges, shows the closed one and the validation rejects the end itself). dynamic: may change in
    flight (the node's on-set callback validates it), otherwise read-only.
    """
    return field(default=default, metadata={"description": description, "range": (lo, hi),
                                            "open": (bool(lo_open), bool(hi_open)), "read_only": not dynamic})


def describe(cls: type, name: str) -> dict:
    """{description, range, open, read_only} of field `name` of section dataclass `cls`."""
    for f in fields(cls):
        if f.name == name:
            meta = dict(f.metadata)
            return {"description": meta.get("description", ""), "range": meta.get("range", (None, None)),
                    "open": meta.get("open", (False, False)), "read_only": meta.get("read_only", True)}
    raise KeyError(name)


def range_text(lo, hi, open_=(False, False)) -> str:
    """The declared range in interval notation: [0.0, 10.0], (0.0, 10.0] for lo_open, ..."""
    return f"{'(' if open_[0] else '['}{lo}, {hi}{')' if open_[1] else ']'}"


def range_problem(cls: type, name: str, value) -> str | None:
    """None if `value` lies in the declared range of field `name` of `cls` (or it declares none); else
    what is wrong, naming the parameter, its value and the range."""
    meta = describe(cls, name)
    lo, hi = meta["range"]
    if lo is None and hi is None or isinstance(value, (bool, str, tuple, list)):
        return None
    lo_open, hi_open = meta["open"]
    inside = (math.isfinite(value) and (lo is None or (value > lo if lo_open else value >= lo))
              and (hi is None or (value < hi if hi_open else value <= hi)))
    if inside:
        return None
    qual = f"{cls.SECTION}.{name}" if getattr(cls, "SECTION", "") else name
    return f"{qual} = {value!r} is outside its range {range_text(lo, hi, meta['open'])}"


def check_declared(obj: Any) -> None:
    """ConfigError if a field of section `obj` lies outside its declared range (`param` lo, hi): the one
    range check of every parameter, called first by each section's validation."""
    for f in fields(obj):
        why = range_problem(type(obj), f.name, getattr(obj, f.name))
        if why:
            raise ConfigError(why)


def closest_name(name: str, known) -> str:
    """' (did you mean X?)' for the known name closest to a misspelt `name`, '' when none is close."""
    import difflib

    near = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return f" (did you mean {near[0]}?)" if near else ""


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
