"""Stale Fast DDS shared-memory files: find and remove what dead processes left in /dev/shm.

Fast DDS's shared-memory transport keeps each participant's segment and listening ports as
files in /dev/shm (``fastrtps_<id>``, ``fastrtps_port<n>``, their ``_el``/``_sl`` lock files and
``sem.fastrtps_port<n>_mutex``). A process that is killed (SIGKILL, a crash, the shutdown
deadline of :mod:`juggler_core.ros.node_main`) leaves them behind. When a later participant
reuses such a port number, Fast DDS 2.14 health-checks the dead port before replacing it and
waits about a third of a second holding the participant's send lock: every publisher of the
process stalls, and a 1 kHz servo loop misses ~350 periods (measured: sim_node missed
351-356 periods in 4 of 8 runs with ~470 stale files present, 0 in 8 runs without them).

:func:`remove_stale_files` does what ``fastdds shm clean`` does, in Python: it removes the
files of the calling user that no live process has mapped or open and that are older than
``min_age_s`` (so a participant that is being created right now is never touched).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

SHM_DIR = Path("/dev/shm")
PREFIXES = ("fastrtps_", "sem.fastrtps_")


def _in_use(directory: Path) -> set[str]:
    """Names of the files in ``directory`` that a readable live process maps or holds open."""
    used: set[str] = set()
    prefix = f"{directory}/"
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/maps", encoding="utf-8", errors="replace") as maps:
                for line in maps:
                    at = line.find(prefix)
                    if at >= 0:
                        used.add(line[at + len(prefix):].split()[0])
            for fd in os.scandir(f"/proc/{entry.name}/fd"):
                target = os.readlink(fd.path)
                if target.startswith(prefix):
                    used.add(target[len(prefix):].split()[0])
        except OSError:  # gone meanwhile, or another user's process
            continue
    return used


def stale_files(directory: Path = SHM_DIR, min_age_s: float = 10.0) -> list[Path]:
    """The calling user's Fast DDS files in ``directory`` that no live process uses and that
    were last modified more than ``min_age_s`` ago."""
    if not directory.is_dir():
        return []
    uid = os.getuid()
    now = time.time()
    candidates = []
    for path in directory.iterdir():
        if not path.name.startswith(PREFIXES):
            continue
        try:
            status = path.stat()
        except OSError:
            continue
        if status.st_uid == uid and now - status.st_mtime > min_age_s:
            candidates.append(path)
    if not candidates:
        return []
    used = _in_use(directory)
    return [path for path in candidates if path.name not in used]


def remove_stale_files(directory: Path = SHM_DIR, min_age_s: float = 10.0) -> int:
    """Remove :func:`stale_files`; the number removed (files that vanished meanwhile are
    skipped)."""
    removed = 0
    for path in stale_files(directory, min_age_s):
        try:
            path.unlink()
            removed += 1
        except OSError:
            continue
    return removed
