"""Test-session set-up: DDS stays on loopback, in a DDS domain of this session's own."""

from __future__ import annotations

import os
import random
import sys
from pathlib import Path

import pytest

# Set before any test imports rclpy or starts a process: they inherit os.environ.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)
if "ROS_DOMAIN_ID" not in os.environ:
    os.environ["ROS_DOMAIN_ID"] = str(random.Random(os.getpid()).randrange(1, 100))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
os.environ.setdefault("MPLBACKEND", "Agg")

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def recorded_spatial_run(tmp_path_factory):
    """One recorded run of the whole spatial graph (small images), shared by the two replay
    tests (test_replay_regression through DDS, test_replay_offline by ``juggler recheck``):
    recording it once saves a graph run of the suite's time."""
    from graph_harness import record_spatial_run

    return record_spatial_run(tmp_path_factory.mktemp("recorded_spatial_run"))
