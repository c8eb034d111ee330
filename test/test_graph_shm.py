"""Stale Fast DDS shared-memory files: only the dead ones go (juggler_core.ros.shm)."""

from __future__ import annotations

import mmap
import os
import time

from juggler_core.ros import shm


def _file(path, age_s: float = 0.0, size: int = 4096):
    path.write_bytes(b"\0" * size)
    if age_s:
        old = time.time() - age_s
        os.utime(path, (old, old))
    return path


def test_only_unused_old_fastdds_files_are_removed(tmp_path) -> None:
    stale = _file(tmp_path / "fastrtps_port7011", age_s=60)
    stale_lock = _file(tmp_path / "sem.fastrtps_port7011_mutex", age_s=60)
    fresh = _file(tmp_path / "fastrtps_0123456789abcdef")  # being created right now
    mapped = _file(tmp_path / "fastrtps_port7013", age_s=60)
    held_open = _file(tmp_path / "fastrtps_port7015_el", age_s=60)
    other = _file(tmp_path / "not_fastdds", age_s=60)
    with open(mapped, "r+b") as stream, open(held_open, "rb"):
        view = mmap.mmap(stream.fileno(), 0)
        try:
            assert set(shm.stale_files(tmp_path, min_age_s=10.0)) == {stale, stale_lock}
            assert shm.remove_stale_files(tmp_path, min_age_s=10.0) == 2
        finally:
            view.close()
    assert not stale.exists() and not stale_lock.exists()
    assert fresh.exists() and mapped.exists() and held_open.exists() and other.exists()
    assert shm.remove_stale_files(tmp_path / "missing") == 0
