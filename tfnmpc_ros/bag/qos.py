"""QoS profiles as rosbag2 stores them in `offered_qos_profiles` (Jazzy, metadata version 9).

The channel metadata value is a YAML list with one map per publisher seen when the recorder
subscribed: enum names as rmw spells them (keep_last, reliable, transient_local, ...), durations as
{sec, nsec} with infinity {sec: 9223372036, nsec: 854775807}. A player that finds no profiles falls
back to default QoS and latched topics stop being latched, so the recorder always writes this key.

Conversion from rclpy objects is duck-typed (enum `.name`, Duration `.nanoseconds`) so this module
imports without rclpy; only `to_rclpy_qos` needs it.
"""

from __future__ import annotations

from typing import Any, Iterable, Mapping, Optional

import yaml

__all__ = [
    "INFINITE_NS",
    "INFINITE",
    "profile_to_dict",
    "default_profile",
    "dump_profiles",
    "parse_profiles",
    "request_for_offers",
    "offer_for_replay",
    "to_rclpy_qos",
    "is_latched",
]

INFINITE_NS = 9223372036854775807  # RMW_DURATION_INFINITE, int64 max nanoseconds
INFINITE = {"sec": 9223372036, "nsec": 854775807}
_ZERO = {"sec": 0, "nsec": 0}

_FIELDS = ("history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
           "liveliness_lease_duration", "avoid_ros_namespace_conventions")
_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")
# Pre-Jazzy bags store enums as integers (rmw enum values).
_INT_NAMES = {
    "history": ["system_default", "keep_last", "keep_all", "unknown"],
    "reliability": ["system_default", "reliable", "best_effort", "unknown", "best_available"],
    "durability": ["system_default", "transient_local", "volatile", "unknown", "best_available"],
    "liveliness": ["system_default", "automatic", "", "manual_by_topic", "unknown",
                   "best_available"],
}


def _duration(value: Any) -> dict:
    """Duration-like (rclpy Duration, ns int, {sec, nsec}) -> {sec, nsec}."""
    if isinstance(value, Mapping):
        sec, nsec = int(value.get("sec", 0)), int(value.get("nsec", 0))
        return {"sec": sec, "nsec": nsec}
    ns = int(getattr(value, "nanoseconds", value))
    if ns >= INFINITE_NS:
        return dict(INFINITE)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _enum_name(field: str, value: Any) -> str:
    if isinstance(value, str):
        return value.lower()
    name = getattr(value, "name", None)
    if name is not None:  # rclpy IntEnum: KEEP_LAST -> keep_last, matches rmw *_to_str
        return str(name).lower()
    names = _INT_NAMES[field]
    index = int(value)
    return names[index] if 0 <= index < len(names) and names[index] else "unknown"


def profile_to_dict(profile: Any) -> dict:
    """rclpy QoSProfile (or a dict in either rosbag2 form) -> normalised rosbag2 v9 map."""
    def get(name, default=None):
        if isinstance(profile, Mapping):
            return profile.get(name, default)
        return getattr(profile, name, default)

    out = {}
    for field in ("history", "reliability", "durability", "liveliness"):
        out[field] = _enum_name(field, get(field, "unknown"))
    out["depth"] = int(get("depth", 0) or 0)
    for field in _DURATIONS:
        value = get(field)
        out[field] = _duration(value) if value is not None else dict(_ZERO)
    out["avoid_ros_namespace_conventions"] = bool(get("avoid_ros_namespace_conventions", False))
    return {key: out[key] for key in _FIELDS}


def default_profile() -> dict:
    """rclcpp/rclpy default publisher QoS (keep_last 10, reliable, volatile)."""
    return profile_to_dict({"history": "keep_last", "depth": 10, "reliability": "reliable",
                            "durability": "volatile", "liveliness": "system_default"})


def dump_profiles(profiles: Iterable[Any]) -> str:
    """The `offered_qos_profiles` string: a YAML block list, keys in rosbag2's order."""
    items = [profile_to_dict(p) for p in profiles]
    if not items:
        return "[]"
    return yaml.safe_dump(items, sort_keys=False, default_flow_style=False).rstrip("\n")


def parse_profiles(text: Optional[str]) -> list[dict]:
    """Inverse of dump_profiles; also reads pre-Jazzy integer enums. Empty/None -> []."""
    if not text:
        return []
    loaded = yaml.safe_load(text)
    if not isinstance(loaded, list):
        raise ValueError("offered_qos_profiles is not a YAML list")
    return [profile_to_dict(item) for item in loaded]


def is_latched(profiles: Iterable[Mapping]) -> bool:
    profiles = list(profiles)
    return bool(profiles) and all(p.get("durability") == "transient_local" for p in profiles)


def request_for_offers(offers: Iterable[Any], depth: int = 1000) -> dict:
    """Subscription QoS compatible with every offered profile, as rosbag2 adapts it.

    Reliable only if all publishers are reliable, transient_local only if all are (then latched
    samples published before we started still arrive). The queue is deep because DDS keeps
    receiving while the executor is busy writing a chunk; at ~1 kHz a 1000-deep queue is 1 s.
    """
    offers = [profile_to_dict(o) for o in offers]
    reliable = bool(offers) and all(o["reliability"] == "reliable" for o in offers)
    request = profile_to_dict({
        "history": "keep_last", "depth": depth,
        "reliability": "reliable" if reliable else "best_effort",
        "durability": "transient_local" if is_latched(offers) else "volatile",
        "liveliness": "system_default",
    })
    return request


def offer_for_replay(profiles: Iterable[Mapping], volatile_depth: int = 100) -> dict:
    """Publisher QoS for replaying a recorded topic.

    Uses the recorded profile when all publishers agreed on the policies that affect matching
    (rosbag2 does the same, else it falls back to defaults). DDS discovery does not carry the
    history, so recordings usually say `unknown`/0: a latched topic then keeps depth 1 (a late
    subscriber gets the last value, as from a latched publisher), other topics get a deep queue.
    """
    profiles = [profile_to_dict(p) for p in profiles]
    if not profiles:
        return default_profile()
    first = profiles[0]
    keys = ("reliability", "durability", "deadline", "liveliness", "liveliness_lease_duration")
    if any(any(p[k] != first[k] for k in keys) for p in profiles[1:]):
        return default_profile()
    offer = dict(first)
    latched = offer["durability"] == "transient_local"
    if offer["history"] != "keep_last" or offer["depth"] <= 0:
        offer["history"], offer["depth"] = "keep_last", 1 if latched else volatile_depth
    elif not latched:
        offer["depth"] = max(offer["depth"], volatile_depth)
    for field in ("reliability", "durability", "liveliness"):
        if offer[field] in ("unknown", "best_available"):
            offer[field] = "system_default"
    return offer


def to_rclpy_qos(profile: Mapping):
    """rosbag2 map -> rclpy.qos.QoSProfile (zero durations mean 'rmw default')."""
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

    p = profile_to_dict(profile)

    def enum(cls, name):
        try:
            return cls[name.upper()]
        except KeyError:
            return cls.SYSTEM_DEFAULT

    def dur(value):
        if value == INFINITE:
            return Duration(nanoseconds=INFINITE_NS)
        return Duration(seconds=value["sec"], nanoseconds=value["nsec"])

    kwargs = dict(
        history=enum(HistoryPolicy, p["history"]),
        depth=max(p["depth"], 1),
        reliability=enum(ReliabilityPolicy, p["reliability"]),
        durability=enum(DurabilityPolicy, p["durability"]),
        liveliness=enum(LivelinessPolicy, p["liveliness"]),
        avoid_ros_namespace_conventions=p["avoid_ros_namespace_conventions"],
    )
    # Zero means "not set"; passing it explicitly is fine, but infinite/explicit values only
    # when recorded, so we do not impose e.g. a lease the original publisher did not have.
    for field in _DURATIONS:
        if p[field] != _ZERO:
            kwargs[field] = dur(p[field])
    return QoSProfile(**kwargs)
