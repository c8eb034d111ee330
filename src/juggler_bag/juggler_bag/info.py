"""``ros2 bag info``-like report of one ``.mcap`` file, from its summary only.

A complete file is described from the summary section (statistics, channels, chunk indexes) and
the ``rosbag2`` metadata record found through the metadata index: opening a 1 GB bag reads a few
kilobytes. A truncated file has no summary; it is scanned (every complete chunk) and the report
says so. No message type support is needed.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from .reader import BagReader

SERVICE_EVENT_SUFFIX = "/_service_event"


def _size(num_bytes: int) -> str:
    value = float(num_bytes)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{value:.1f} {unit}" if unit != "B" else f"{int(value)} B"
        value /= 1024
    return f"{num_bytes} B"  # pragma: no cover


def _stamp(ns: int | None) -> str:
    if ns is None:
        return "-"
    sec, nsec = divmod(ns, 1_000_000_000)
    try:
        local = time.strftime("%b %e %Y %H:%M:%S", time.localtime(sec))
    except (OverflowError, OSError, ValueError):  # a damaged time stamp
        local = "(out of range)"
    return f"{local}.{nsec:09d} ({sec}.{nsec:09d})"


def bag_info(path: str | os.PathLike, *, progress: bool = False) -> dict:
    """Facts about a bag as a JSON-able dict (times in ns, frequencies in Hz).

    Keys: path, size_bytes, storage_id, profile, library, ros_distro, duration_ns, start_ns,
    end_ns, message_count, compression, chunk_count, indexed, truncated, problem, topics (list of
    dicts: name, type, count, frequency_hz, serialization_format, type_hash, qos_profiles) and
    services (the ``/_service_event`` topics, same form), warnings (damage read past, with
    byte offsets). Frequency is count / bag duration. ``progress``: a bar on stderr (when it
    is a terminal) while a truncated file is scanned.
    """
    with BagReader(path, progress=progress) as bag:
        duration = bag.duration
        distro = ""
        if bag.metadata is not None:
            distro = str(bag.metadata.get("ros_distro") or "")
        topics, services = [], []
        for info in sorted(bag.topics.values(), key=lambda t: t.name):
            entry = {
                "name": info.name, "type": info.type, "count": info.message_count,
                "frequency_hz": info.message_count / (duration * 1e-9) if duration > 0 else 0.0,
                "serialization_format": info.serialization_format, "type_hash": info.type_hash,
                "qos_profiles": len(info.offered_qos),
            }
            (services if info.name.endswith(SERVICE_EVENT_SUFFIX) else topics).append(entry)
        return {
            "path": str(Path(path)), "size_bytes": bag.size_bytes, "storage_id": "mcap",
            "profile": bag.profile, "library": bag.library, "ros_distro": distro,
            "duration_ns": duration, "start_ns": bag.start_time, "end_ns": bag.end_time,
            "message_count": bag.message_count, "compression": list(bag.compression),
            "chunk_count": bag.chunk_count, "indexed": bag.indexed, "truncated": bag.truncated,
            "problem": bag.problem, "warnings": list(bag.warnings), "topics": topics,
            "services": services,
        }


def format_info(info: dict) -> str:
    """The report as ``ros2 bag info`` lays it out, plus frequency, compression and integrity."""
    label = "{:<19}".format
    lines = [
        label("Files:") + Path(info["path"]).name,
        label("Bag size:") + _size(info["size_bytes"]),
        label("Storage id:") + info["storage_id"]
        + (f" (profile {info['profile']})" if info["profile"] != "ros2" else ""),
        label("ROS Distro:") + (info["ros_distro"] or "unknown"),
        label("Duration:") + f"{info['duration_ns'] / 1e9:.9f}s",
        label("Start:") + _stamp(info["start_ns"]),
        label("End:") + _stamp(info["end_ns"]),
        label("Messages:") + str(info["message_count"]),
        label("Compression:") + ", ".join(info["compression"] or ["none"])
        + f" ({info['chunk_count']} chunks)",
    ]
    for warning in info.get("warnings", []):
        lines.append(label("Damage:") + warning)
    if info["truncated"] or not info["indexed"]:
        lines.append(label("Integrity:") + ("TRUNCATED: " if info["truncated"] else "")
                     + f"{info['problem']}; counts come from a scan of the complete chunks")

    def block(title: str, entries: list[dict], kind: str) -> None:
        width = max(19, len(title) + 1)
        if not entries:
            lines.append(title)
            return
        for i, entry in enumerate(entries):
            lines.append((title if i == 0 else "").ljust(width)
                         + f"{kind}: {entry['name']} | Type: {entry['type'] or '(no schema)'} | "
                         f"Count: {entry['count']} | Frequency: {entry['frequency_hz']:.2f} Hz | "
                         f"Serialization Format: {entry['serialization_format']}")

    block("Topic information:", info["topics"], "Topic")
    lines.append(label("Services:") + str(len(info["services"])))
    block("Service information:", info["services"], "Service")
    return "\n".join(lines)
