"""Helpers to build diagnostic_msgs/DiagnosticArray for /diagnostics.

    array = diagnostic_array(stamp, [
        status(f"{node_name}: servo loop", OK, "holding 1000 Hz", {"rate_hz": 999.8}),
    ])

Status names are ``<node name>: <part>`` (what diagnostic_aggregator and Foxglove group by);
``hardware_id`` is the system (``line``, ``spatial``) or the camera. Values are written with
``repr``-free formatting: floats with 6 significant digits, booleans as ``true``/``false``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

OK = 0
WARN = 1
ERROR = 2
STALE = 3

LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}


def format_value(value: Any) -> str:
    """A diagnostic value as text: 6 significant digits for floats, true/false for booleans."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def status(
    name: str,
    level: int | bytes,
    message: str,
    values: Mapping[str, Any] | None = None,
    hardware_id: str = "",
) -> DiagnosticStatus:
    """One DiagnosticStatus with key/value pairs (``level`` is OK, WARN, ERROR or STALE)."""
    return DiagnosticStatus(
        level=level if isinstance(level, bytes) else bytes([level]),
        name=name,
        message=message,
        hardware_id=hardware_id,
        values=[KeyValue(key=k, value=format_value(v)) for k, v in (values or {}).items()],
    )


def diagnostic_array(stamp: Time, statuses: Iterable[DiagnosticStatus]) -> DiagnosticArray:
    """The array published on /diagnostics."""
    array = DiagnosticArray()
    array.header.stamp = stamp
    array.status = list(statuses)
    return array


def loop_values(stats: Any) -> dict[str, Any]:
    """The servo-loop keys of /diagnostics (docs/interfaces.md) from a paced loop's LoopStats."""
    return {
        "rate_hz": stats.rate_hz,
        "achieved_rate_hz": stats.achieved_rate_hz,
        "delivered_ratio": stats.delivered_ratio,
        "ticks": stats.ticks,
        "missed": stats.missed,
        "early_ticks": getattr(stats, "early_ticks", 0),
        "overruns": stats.overruns,
        "jitter_p99_ms": stats.jitter_p99_ms,
        "jitter_max_ms": stats.jitter_max_ms,
        "wake_latency_p99_ms": stats.wake_latency_p99_ms,
        "tick_duration_p99_ms": stats.tick_duration_p99_ms,
        "tick_cpu_mean_us": getattr(stats, "tick_cpu_mean_us", 0.0),
        "tick_cpu_p50_us": getattr(stats, "tick_cpu_p50_us", 0.0),
        "tick_cpu_p99_us": getattr(stats, "tick_cpu_p99_us", 0.0),
        "realtime": bool(getattr(stats, "realtime", False)),
    }


def loop_status(name: str, stats: Any, hardware_id: str = "", minimum_ratio: float = 0.995
                ) -> DiagnosticStatus:
    """``<node>: servo loop``: OK while at least ``minimum_ratio`` of the periods are delivered."""
    level = OK if stats.delivered_ratio >= minimum_ratio else WARN
    return status(f"{name}: servo loop", level,
                  f"{stats.achieved_rate_hz:.1f} Hz of {stats.rate_hz:g} Hz",
                  loop_values(stats), hardware_id)


#: How long a stopping node waits for its last diagnostics to be acknowledged [s].
FINAL_ACK_TIMEOUT_S = 1.0


def wait_acknowledged(publisher: Any, timeout_s: float = FINAL_ACK_TIMEOUT_S) -> bool:
    """Block until every subscriber has acknowledged what ``publisher`` (reliable) sent, or
    ``timeout_s`` passes; True when acknowledged. A node's final diagnostics (its loop's
    figures, which the launcher's summary reports) must not be lost because the node's
    participant went away first; a fixed sleep is too short on a loaded machine."""
    from rclpy.duration import Duration

    return bool(publisher.wait_for_all_acked(Duration(nanoseconds=round(timeout_s * 1e9))))
