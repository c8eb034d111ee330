"""Offered QoS profiles in rosbag2's serialized form (pure Python, no rclpy).

rosbag2 stores the QoS each publisher offered as a YAML list in the channel metadata key
``offered_qos_profiles`` (and in the ``rosbag2`` metadata record). Metadata version 8, which the
project writes (the form of the real bags in ``../shared/bags/rosbag2/``), spells the policies as
the integer RMW enum values and durations as ``{sec, nsec}``; version 9 spells the policies as
strings (``keep_last``, ``reliable`` ...). :func:`parse_qos_yaml` reads both, and the Foxy-era
"infinite" durations.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import yaml
from juggler_core.errors import BagError

#: RMW_DURATION_INFINITE as nanoseconds (``{sec: 9223372036, nsec: 854775807}``).
INFINITE_NS = 9223372036854775807

# RMW enum values (rmw/types.h).
HISTORY_SYSTEM_DEFAULT, HISTORY_KEEP_LAST, HISTORY_KEEP_ALL, HISTORY_UNKNOWN = 0, 1, 2, 3
RELIABILITY_RELIABLE, RELIABILITY_BEST_EFFORT = 1, 2
DURABILITY_TRANSIENT_LOCAL, DURABILITY_VOLATILE = 1, 2
LIVELINESS_AUTOMATIC = 1

_POLICY_NAMES = {
    "history": {"system_default": 0, "keep_last": 1, "keep_all": 2, "unknown": 3},
    "reliability": {"system_default": 0, "reliable": 1, "best_effort": 2, "unknown": 3,
                    "best_available": 4},
    "durability": {"system_default": 0, "transient_local": 1, "volatile": 2, "unknown": 3,
                   "best_available": 4},
    "liveliness": {"system_default": 0, "automatic": 1, "manual_by_node": 2,
                   "manual_by_topic": 3, "unknown": 4, "best_available": 5},
}

# Durations that older RMW implementations reported for "infinite" (rosbag2_storage/qos.cpp).
_FOXY_INFINITE = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF),
                  divmod(0x7FFFFFFFFFFFFFFF, 1_000_000_000)}


@dataclass(frozen=True)
class OfferedQos:
    """One publisher's offered QoS, as rosbag2 records it.

    Policies are RMW enum integers; durations are integer nanoseconds (``INFINITE_NS`` = infinite).
    Discovery reports ``history`` as UNKNOWN (3) and ``depth`` 0: history does not travel over the
    wire, so a player chooses its own (rosbag2: keep last 10).
    """

    history: int = HISTORY_UNKNOWN
    depth: int = 0
    reliability: int = RELIABILITY_RELIABLE
    durability: int = DURABILITY_VOLATILE
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: int = LIVELINESS_AUTOMATIC
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False


def _duration_yaml(name: str, nanoseconds: int) -> str:
    sec, nsec = divmod(int(nanoseconds), 1_000_000_000)
    return f"  {name}:\n    sec: {sec}\n    nsec: {nsec}"


def qos_yaml(profiles: Iterable[OfferedQos]) -> str:
    """The ``offered_qos_profiles`` text exactly as rosbag2 (metadata version 8) writes it.

    One list entry per publisher, no trailing newline; an empty list is ``[]``.
    """
    entries = []
    for qos in profiles:
        entries.append("\n".join((
            f"- history: {qos.history}",
            f"  depth: {qos.depth}",
            f"  reliability: {qos.reliability}",
            f"  durability: {qos.durability}",
            _duration_yaml("deadline", qos.deadline_ns),
            _duration_yaml("lifespan", qos.lifespan_ns),
            f"  liveliness: {qos.liveliness}",
            _duration_yaml("liveliness_lease_duration", qos.liveliness_lease_duration_ns),
            "  avoid_ros_namespace_conventions: " + ("true" if qos.avoid_ros_namespace_conventions
                                                     else "false"),
        )))
    return "\n".join(entries) if entries else "[]"


def _policy(entry: dict, key: str, default: int) -> int:
    value = entry.get(key, default)
    if isinstance(value, bool):
        raise BagError(f"offered_qos_profiles: '{key}' has a boolean value")
    if isinstance(value, int):
        return value
    try:
        return _POLICY_NAMES[key][str(value).strip().lower()]
    except KeyError:
        raise BagError(f"offered_qos_profiles: unknown {key} '{value}'") from None


def _duration(entry: dict, key: str) -> int:
    value = entry.get(key)
    if value is None:
        return INFINITE_NS
    if not isinstance(value, dict):
        raise BagError(f"offered_qos_profiles: '{key}' is not a {{sec, nsec}} mapping")
    sec, nsec = int(value.get("sec", 0)), int(value.get("nsec", 0))
    if (sec, nsec) in _FOXY_INFINITE or (sec, nsec) == (0, 0):
        # 0/0 is "unspecified" in old bags: the RMW default, which is infinite.
        return INFINITE_NS
    return min(sec * 1_000_000_000 + nsec, INFINITE_NS)


def parse_qos_yaml(text: str | None) -> tuple[OfferedQos, ...]:
    """Parse ``offered_qos_profiles`` (metadata version 8 integers or version 9 strings).

    An empty or missing value gives no profiles (a player then uses rosbag2's default offer:
    keep last 10, reliable, volatile). Raises :class:`BagError` on malformed text.
    """
    if text is None or not text.strip():
        return ()
    try:
        entries = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise BagError(f"offered_qos_profiles is not valid YAML: {error}") from None
    if entries is None:
        return ()
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise BagError("offered_qos_profiles is not a YAML list of mappings")
    try:
        return tuple(_offered(entry) for entry in entries)
    except (TypeError, ValueError, OverflowError) as error:
        raise BagError(f"offered_qos_profiles has a malformed value: {error}") from None


def _offered(entry: dict) -> OfferedQos:
    return OfferedQos(
            history=_policy(entry, "history", HISTORY_UNKNOWN),
            depth=int(entry.get("depth", 0)),
            reliability=_policy(entry, "reliability", RELIABILITY_RELIABLE),
            durability=_policy(entry, "durability", DURABILITY_VOLATILE),
            deadline_ns=_duration(entry, "deadline"),
            lifespan_ns=_duration(entry, "lifespan"),
            liveliness=_policy(entry, "liveliness", LIVELINESS_AUTOMATIC),
            liveliness_lease_duration_ns=_duration(entry, "liveliness_lease_duration"),
            avoid_ros_namespace_conventions=bool(entry.get("avoid_ros_namespace_conventions",
                                                           False)),
        )


def playback_qos(profiles: Iterable[OfferedQos]) -> OfferedQos:
    """The profile a player offers, chosen as rosbag2's ``adapt_offer_to_recorded_offers`` does.

    No recorded offer: the default (keep last 10, reliable, volatile). All offers alike in the
    policies that decide compatibility (reliability, durability, deadline, liveliness and its
    lease): the first one with keep-last-10 history. Mixed offers: the default.
    """
    profiles = tuple(profiles)
    default = OfferedQos(history=HISTORY_KEEP_LAST, depth=10)
    if not profiles:
        return default

    def key(qos: OfferedQos) -> tuple:
        return (qos.reliability, qos.durability, qos.deadline_ns, qos.liveliness,
                qos.liveliness_lease_duration_ns)

    if all(key(p) == key(profiles[0]) for p in profiles):
        first = profiles[0]
        return OfferedQos(HISTORY_KEEP_LAST, 10, first.reliability, first.durability,
                          first.deadline_ns, first.lifespan_ns, first.liveliness,
                          first.liveliness_lease_duration_ns,
                          first.avoid_ros_namespace_conventions)
    return default


def parse_qos_overrides(text: str, source: str = "QoS overrides") -> dict[str, OfferedQos]:
    """A rosbag2 ``--qos-profile-overrides-path`` file: ``{topic: {history, depth,
    reliability, durability, deadline, lifespan, liveliness, liveliness_lease_duration,
    avoid_ros_namespace_conventions}}`` (policy names or RMW integers, durations as
    ``{sec, nsec}``). Unset keys: keep last 10, reliable, volatile, infinite durations.
    BagError naming ``source`` on malformed text."""
    try:
        entries = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise BagError(f"{source} is not valid YAML: {error}") from None
    if entries is None:
        return {}
    if not isinstance(entries, dict) or not all(isinstance(v, dict) for v in entries.values()):
        raise BagError(f"{source}: expected a mapping of topic names to QoS mappings")
    known = {"history", "depth", "reliability", "durability", "deadline", "lifespan",
             "liveliness", "liveliness_lease_duration", "avoid_ros_namespace_conventions"}
    overrides = {}
    for topic, entry in entries.items():
        unknown = sorted(set(entry) - known)
        if unknown:
            raise BagError(f"{source}: {topic}: unknown QoS keys {', '.join(unknown)}")
        try:
            qos = _offered({"history": "keep_last", "depth": 10, **entry})
        except (TypeError, ValueError, OverflowError) as error:
            raise BagError(f"{source}: {topic}: {error}") from None
        except BagError as error:
            raise BagError(f"{source}: {topic}: {error}") from None
        if qos.history == 1 and qos.depth < 1:
            raise BagError(f"{source}: {topic}: keep_last needs a depth >= 1")
        overrides[str(topic)] = qos
    return overrides


def read_qos_overrides(path: str | None) -> dict[str, OfferedQos]:
    """:func:`parse_qos_overrides` of a file (``{}`` for None); BagError when unreadable."""
    if not path:
        return {}
    try:
        with open(path, encoding="utf-8") as stream:
            text = stream.read()
    except (OSError, UnicodeDecodeError) as error:
        raise BagError(f"cannot read the QoS overrides {path}: "
                       f"{getattr(error, 'strerror', None) or error}") from None
    return parse_qos_overrides(text, path)
