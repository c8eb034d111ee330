"""The process environment the ROS 2 wheels need, set before rclpy or ament_index is used.

``juggler record`` / ``juggler play`` / ``recorder_node`` must work from a plain shell:

- ``AMENT_PREFIX_PATH``: ament_index (message definitions, type hashes) raises when it is
  unset. This interpreter's prefix (the venv the ROS 2 wheels are installed in) is appended
  when it holds an ament index and is not listed yet.
- ``ROS_AUTOMATIC_DISCOVERY_RANGE``: unset, Fast DDS discovers by multicast on every
  interface. It defaults to ``LOCALHOST`` here (unless the deprecated ``ROS_LOCALHOST_ONLY``
  says otherwise); set it to ``SUBNET`` to record other machines.

The caller logs the returned notes once its node has a logger.
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping
from pathlib import Path


def prepare_ros_environment(environ: MutableMapping[str, str] | None = None) -> list[str]:
    """Fill in what is missing in ``environ`` (default ``os.environ``); return notes to log."""
    environ = os.environ if environ is None else environ
    notes: list[str] = []
    if not environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") and not environ.get("ROS_LOCALHOST_ONLY"):
        environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        notes.append("ROS_AUTOMATIC_DISCOVERY_RANGE is not set: using LOCALHOST (DDS stays on "
                     "this machine; set it to SUBNET to reach other hosts)")
    paths = [p for p in environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefix = sys.prefix
    if (Path(prefix) / "share" / "ament_index").is_dir() and prefix not in paths:
        environ["AMENT_PREFIX_PATH"] = os.pathsep.join([*paths, prefix])
        if not paths:
            notes.append(f"AMENT_PREFIX_PATH is not set: using {prefix} (where the ROS 2 "
                         "packages of this interpreter are installed)")
    return notes
