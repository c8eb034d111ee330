"""Stale Fast DDS shared-memory files: find and remove what dead processes left in /dev/shm.

Fast DDS's shared-memory transport keeps each participant's segment and listening ports as
files in /dev/shm (``fastrtps_<id>``, ``fastrtps_port<n>``, their ``_el``/``_sl`` lock files and
``sem.fastrtps_port<n>_mutex``). A process that is killed (SIGKILL, a crash, the shutdown
deadline of :mod:`juggler_core.ros.node_main`) leaves them behind. When a later participant
reuses such a port number, Fast DDS 2.14 health-checks the dead port before replacing it and
waits about a third of a second holding the participant's send lock: every publisher of the
process stalls, and a 1 kHz servo loop misses ~350 periods (measured: sim_node missed
351-356 periods in 4 of 8 runs with ~470 stale files present, 0 in 8 runs without them).

:func:`remove_stale_files` does what ``fastdds shm clean`` does, in Python, one resource at a
time: a segment or port goes with its companions (its ``_el``/``_sl`` lock files and its named
mutex ``sem.<name>_mutex``), and only when every one of them belongs to the calling user and
is older than ``min_age_s`` (so a participant that is being created right now is never
touched). A resource with lock files is dead when no live process holds one of them open (the
listener's flock is on an open file): then it goes whole, even while writers still map the
segment of a dead listener's port, as ``fastdds shm clean`` removes it. A resource without
lock files is dead when none of its files is mapped or open. A live resource keeps every file:
its named mutex is open by no one between Fast DDS's opens of the port, and removed while
another process opened the port it would let two processes into the port at once (the earlier
rule, file by file, removed them). That has a price when a node
restarts on a port number its dead predecessor used while the others still write to it:
their writers take that port's mutex over and over to check it, and the restarted node waits
for it (a sim restarted against a running spatial graph missed 285-687 periods at start in 6
of 15 restarts, 0-15 in the others; 85 at most in 13 restarts while the mutexes were removed;
measured with Fast DDS's default health check, before juggler_core.ros.qos shortened it; the
sim releases its ball seconds later, so it juggles either way).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

SHM_DIR = Path("/dev/shm")
PREFIXES = ("fastrtps_", "sem.fastrtps_")
LOCK_SUFFIXES = ("_el", "_sl")
COMPANION_SUFFIXES = (*LOCK_SUFFIXES, "_mutex")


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


def resource_of(name: str) -> str:
    """The segment or port a Fast DDS file belongs to: ``fastrtps_port7011`` for
    ``fastrtps_port7011``, ``fastrtps_port7011_el``, ``fastrtps_port7011_sl`` and
    ``sem.fastrtps_port7011_mutex``."""
    if name.startswith("sem."):
        name = name[len("sem."):]
    for suffix in COMPANION_SUFFIXES:
        if name.endswith(suffix):
            return name[:-len(suffix)]
    return name


def stale_files(directory: Path = SHM_DIR, min_age_s: float = 10.0) -> list[Path]:
    """The Fast DDS files in ``directory`` of the dead resources (:func:`resource_of`; the
    module docstring) whose every file belongs to the calling user and was last modified more
    than ``min_age_s`` ago."""
    if not directory.is_dir():
        return []
    uid = os.getuid()
    now = time.time()
    resources: dict[str, list[Path]] = {}
    kept: set[str] = set()
    for path in directory.iterdir():
        if not path.name.startswith(PREFIXES):
            continue
        resource = resource_of(path.name)
        try:
            status = path.stat()
        except OSError:
            continue
        resources.setdefault(resource, []).append(path)
        if status.st_uid != uid or now - status.st_mtime <= min_age_s:
            kept.add(resource)
    if len(kept) == len(resources):
        return []
    used = _in_use(directory)
    stale = []
    for resource, paths in resources.items():
        locks = [path for path in paths if path.name.endswith(LOCK_SUFFIXES)]
        if resource not in kept and not any(path.name in used for path in locks or paths):
            stale.extend(paths)
    return sorted(stale)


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
