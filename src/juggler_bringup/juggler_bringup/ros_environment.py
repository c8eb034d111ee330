"""What the ROS 2 wheels need in the environment: set once, for every ``juggler`` command.

``juggler`` works from a plain shell (no ``source /opt/ros/...``, no Makefile):

- ``AMENT_PREFIX_PATH``: the wheels install the message packages under the venv's
  ``share/``, where ``ament_index_python`` (and rosidl's type support) look for them only
  when this names the venv. Unset, it becomes the running Python's prefix (the venv).
- ``ROS_AUTOMATIC_DISCOVERY_RANGE``: Fast DDS discovers peers by multicast on every
  interface by default. Unset, it becomes ``LOCALHOST``: DDS stays on this computer unless
  the user chooses otherwise (``SUBNET``, or ``--transport``, docs/hardware.md), and the
  command says so once (:func:`prepare` returns the note).

:func:`prepare` runs in :func:`juggler_bringup.cli.main` before any command touches rclpy;
:func:`defaults` gives the same values to the environments of the launcher's nodes.
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping

DISCOVERY_RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
DEFAULT_RANGE = "LOCALHOST"
NOTE = (f"{DISCOVERY_RANGE} was not set: using {DEFAULT_RANGE} (DDS stays on this computer; "
        f"set {DISCOVERY_RANGE}=SUBNET to reach others)")


def defaults(environ: MutableMapping[str, str]) -> list[str]:
    """Set what is missing in ``environ``; the notes to show the user (one per default that
    changes what the user would otherwise get)."""
    notes = []
    if not environ.get("AMENT_PREFIX_PATH"):
        environ["AMENT_PREFIX_PATH"] = sys.prefix
    if not environ.get(DISCOVERY_RANGE):
        environ[DISCOVERY_RANGE] = DEFAULT_RANGE
        notes.append(NOTE)
    return notes


def prepare() -> list[str]:
    """:func:`defaults` on this process's environment (inherited by every child)."""
    return defaults(os.environ)
