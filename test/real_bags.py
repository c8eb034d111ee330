"""The real rosbag2 bags of ``shared/bags/rosbag2/`` (beside the repository, as CI lays it out,
or /work/shared) as pytest parameters; one skipped parameter with the reason when absent."""

from __future__ import annotations

from pathlib import Path

import pytest

_CANDIDATES = (Path(__file__).resolve().parents[2] / "shared" / "bags" / "rosbag2",
               Path("/work/shared/bags/rosbag2"))
REAL = next((path for path in _CANDIDATES if path.is_dir()), _CANDIDATES[0])
REAL_BAGS = sorted(REAL.glob("*.mcap"))


def real_bag_params() -> list:
    """``pytest.param(path, id=name)`` per real bag, or one skip saying where they were looked
    for (instead of collecting nothing, silently)."""
    if REAL_BAGS:
        return [pytest.param(path, id=path.name) for path in REAL_BAGS]
    where = " or ".join(str(path) for path in _CANDIDATES)
    return [pytest.param(None, id="no-real-bags", marks=pytest.mark.skip(
        reason=f"the real rosbag2 bags are absent (looked in {where}): ../shared is missing"))]


def require_real_bags() -> None:
    """Skip the calling test, with the reason, when the real bags are absent."""
    if not REAL_BAGS:
        pytest.skip(f"the real rosbag2 bags are absent (looked in {REAL}): ../shared is missing")
