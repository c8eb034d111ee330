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


def test_a_port_and_its_companions_go_together_or_not_at_all(tmp_path) -> None:
    # a live port: its listener holds the lock file open; its named mutex is open by no one
    # between Fast DDS's opens of the port, and must stay all the same
    live = [_file(tmp_path / "fastrtps_port7021", age_s=60),
            _file(tmp_path / "fastrtps_port7021_el", age_s=60),
            _file(tmp_path / "sem.fastrtps_port7021_mutex", age_s=60)]
    # a segment whose lock file was just created: the whole segment is being created
    young = [_file(tmp_path / "fastrtps_fedcba9876543210", age_s=60),
             _file(tmp_path / "fastrtps_fedcba9876543210_el")]
    # a port whose listener died: its writers still map it, its lock file is held by no one
    zombie = [_file(tmp_path / "fastrtps_port7023", age_s=60),
              _file(tmp_path / "fastrtps_port7023_el", age_s=60),
              _file(tmp_path / "sem.fastrtps_port7023_mutex", age_s=60)]
    dead = [_file(tmp_path / "fastrtps_port7025", age_s=60),
            _file(tmp_path / "fastrtps_port7025_sl", age_s=60),
            _file(tmp_path / "sem.fastrtps_port7025_mutex", age_s=60)]
    with open(live[1], "rb"), open(zombie[0], "r+b") as stream:
        view = mmap.mmap(stream.fileno(), 0)
        try:
            assert shm.stale_files(tmp_path, min_age_s=10.0) == sorted(zombie + dead)
            assert shm.remove_stale_files(tmp_path, min_age_s=10.0) == len(zombie + dead)
        finally:
            view.close()
    assert all(path.exists() for path in live + young)
    assert not any(path.exists() for path in zombie + dead)


def test_every_companion_names_its_resource() -> None:
    names = ("fastrtps_port7011", "fastrtps_port7011_el", "fastrtps_port7011_sl",
             "sem.fastrtps_port7011_mutex")
    assert {shm.resource_of(name) for name in names} == {"fastrtps_port7011"}
    assert shm.resource_of("fastrtps_port_3_7011_el") == "fastrtps_port_3_7011"
    assert shm.resource_of("fastrtps_0123456789abcdef") == "fastrtps_0123456789abcdef"
