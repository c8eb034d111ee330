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


def pytest_collection_modifyitems(config, items):
    """Tests marked ``ros`` start nodes (real-time loops over DDS), those marked ``timing``
    measure timing in-process: under pytest-xdist (``make test``: ``-n CORES --dist
    loadgroup``) they all go to one worker and run one at a time, as without xdist, while the
    other workers run the in-process tests beside them."""
    one_worker = pytest.mark.xdist_group("ros")
    for item in items:
        if item.get_closest_marker("ros") or item.get_closest_marker("timing"):
            item.add_marker(one_worker)


@pytest.fixture(scope="session")
def recorded_spatial_run(tmp_path_factory):
    """One recorded run of the whole spatial graph (small images), shared by the two replay
    tests (test_replay_regression through DDS, test_replay_offline by ``juggler recheck``):
    recording it once saves a graph run of the suite's time."""
    from graph_harness import record_spatial_run

    return record_spatial_run(tmp_path_factory.mktemp("recorded_spatial_run"))
