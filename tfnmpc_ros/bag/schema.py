"""Message definition text for MCAP schemas, in the layout rosbag2 writes (no rclpy needed).

A schema must carry the *complete* definition: readers that never saw our packages (rosbags,
mcap_ros2, Foxglove) build their decoders from it. The `ros2msg` layout is the root `.msg` text,
then for every dependency (depth first, each type once) a line of 80 `=`, a line `MSG: pkg/Type` and that
type's `.msg` text. Dependencies of one type are visited in sorted order, as rosbag2's
LocalMessageDefinitionSource does, so our text matches what `ros2 bag record` stores for the same
installed interfaces. Files are read from `share/<pkg>/msg/` found through the ament index, falling
back to `sys.prefix/share` (a venv of ROS wheels has no AMENT_PREFIX_PATH unless someone sets it).
If a type has no `.msg` file the `.idl` files are used instead (encoding `ros2idl`).
"""

from __future__ import annotations

import functools
import json
import os
import re
import sys
from pathlib import Path
from typing import Iterable, NamedTuple, Optional

__all__ = [
    "SchemaError",
    "MessageDefinition",
    "SEPARATOR",
    "PRIMITIVE_TYPES",
    "split_type_name",
    "schema_name",
    "share_dir",
    "msg_dependencies",
    "message_definition",
    "type_hash",
]

SEPARATOR = "=" * 80

# Builtin field types of the .msg format; anything else names another message.
PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})

_NAME = r"[A-Za-z][A-Za-z0-9_]*"
_TYPE_RE = re.compile(rf"^({_NAME})(?:/(?:msg/)?({_NAME}))?$")
_IDL_INCLUDE_RE = re.compile(r'^\s*#include\s+[<"]([A-Za-z0-9_/]+)\.idl[>"]', re.MULTILINE)


class SchemaError(LookupError):
    """A type name cannot be parsed or its interface files cannot be found."""


class MessageDefinition(NamedTuple):
    """What goes into an MCAP Schema record."""

    name: str  # "pkg/msg/Type": rosbags rejects "pkg/Type" here
    encoding: str  # "ros2msg" or "ros2idl"
    text: str

    @property
    def data(self) -> bytes:
        return self.text.encode("utf-8")


def split_type_name(type_name: str) -> tuple[str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> ('pkg', 'Type')."""
    parts = type_name.strip().split("/")
    if len(parts) == 3 and parts[1] == "msg":
        parts = [parts[0], parts[2]]
    if len(parts) != 2 or not all(re.fullmatch(_NAME, p) for p in parts):
        raise SchemaError(f"not a message type name: {type_name!r}")
    return parts[0], parts[1]


def schema_name(type_name: str) -> str:
    pkg, name = split_type_name(type_name)
    return f"{pkg}/msg/{name}"


def _prefixes() -> list[Path]:
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    return prefixes


@functools.lru_cache(maxsize=None)
def share_dir(package: str) -> Path:
    """share/<package> of an installed interface package."""
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(package))
    except Exception:  # not in the index, no index, or no AMENT_PREFIX_PATH at all
        pass
    for prefix in _prefixes():
        candidate = prefix / "share" / package
        if (candidate / "msg").is_dir():
            return candidate
    raise SchemaError(f"interface package {package!r} not found (AMENT_PREFIX_PATH or "
                      f"{sys.prefix}/share)")


@functools.lru_cache(maxsize=None)
def _interface_text(package: str, name: str, ext: str) -> str:
    path = share_dir(package) / "msg" / f"{name}.{ext}"
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SchemaError(f"cannot read {path}: {exc}") from None


def _field_type(line: str) -> Optional[str]:
    """Base type of a field or constant line of a .msg file, None for comments and blanks."""
    code = line.split("#", 1)[0].strip()
    if not code:
        return None
    token = code.split()[0]
    token = token.split("[", 1)[0]  # float64[36], Foo[], Foo[<=3]
    token = token.split("<=", 1)[0]  # string<=10
    return token


def msg_dependencies(text: str, package: str) -> list[str]:
    """Message types a .msg text refers to, as 'pkg/Type', sorted and unique.

    A bare name means the same package, except 'Header' (std_msgs/Header, as rosidl resolves it).
    """
    deps = set()
    for line in text.splitlines():
        base = _field_type(line)
        if base is None or base in PRIMITIVE_TYPES:
            continue
        match = _TYPE_RE.match(base)
        if not match:
            raise SchemaError(f"cannot parse field type {base!r} in {package}")
        if match.group(2):
            deps.add(f"{match.group(1)}/{match.group(2)}")
        elif base == "Header":
            deps.add("std_msgs/Header")
        else:
            deps.add(f"{package}/{base}")
    return sorted(deps)


def _full_text(root: str, ext: str, deps_of, label: str) -> str:
    """Depth-first concatenation; every dependency once, in the order it is first met."""
    seen: set[str] = set()

    def append(type_name: str, depth: int) -> str:
        if depth > 50:
            raise SchemaError(f"recursive message definition while resolving {root}")
        pkg, name = split_type_name(type_name)
        text = _interface_text(pkg, name, ext)
        out = text
        for dep in deps_of(text, pkg):
            if dep in seen:
                continue
            seen.add(dep)
            out += f"\n{SEPARATOR}\n{label}: {dep}\n" + append(dep, depth + 1)
        return out

    return append(root, 0)


def _idl_dependencies(text: str, _package: str) -> list[str]:
    return sorted(set(_IDL_INCLUDE_RE.findall(text)))


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> MessageDefinition:
    """Complete definition of 'pkg/msg/Type' ready for an MCAP Schema record."""
    pkg, name = split_type_name(type_name)
    full = f"{pkg}/msg/{name}"
    try:
        text = _full_text(f"{pkg}/{name}", "msg", msg_dependencies, "MSG")
        return MessageDefinition(full, "ros2msg", text)
    except SchemaError as msg_error:
        # Fallback as rosbag2 does: the IDL files (root preceded by its own delimiter too).
        try:
            body = _full_text(full, "idl", _idl_dependencies, "IDL")
        except SchemaError:
            raise msg_error from None
        return MessageDefinition(full, "ros2idl", f"{SEPARATOR}\nIDL: {full}\n{body}")


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> Optional[str]:
    """'RIHS01_...' type description hash from share/<pkg>/msg/<Type>.json, None if absent."""
    pkg, name = split_type_name(type_name)
    try:
        path = share_dir(pkg) / "msg" / f"{name}.json"
        entries = json.loads(path.read_text(encoding="utf-8")).get("type_hashes", [])
    except (SchemaError, OSError, ValueError):
        return None
    full = f"{pkg}/msg/{name}"
    for entry in entries:
        if entry.get("type_name") == full:
            return entry.get("hash_string")
    return None


def dependency_names(definition: MessageDefinition) -> Iterable[str]:
    """Types listed after the root in a full text (for tests and diagnostics)."""
    prefix = "MSG: " if definition.encoding == "ros2msg" else "IDL: "
    return [line[len(prefix):] for line in definition.text.splitlines() if line.startswith(prefix)]
