"""``juggler launch`` leaves no orphan: ``kill -9`` of the launcher takes every node with it.

The nodes run in sessions of their own (a terminal's Ctrl-C reaches only the launcher), so
nothing but PR_SET_PDEATHSIG (launcher.die_with_parent) ends them when the launcher is
killed outright. They get SIGTERM, their ordinary clean stop: the recorder closes its bag
(summary written: no recorded data lost), and it left out the topics ``--record-exclude``
named.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time

import pytest
from graph_harness import REPO_ROOT, domain, pid_alive, ros_env
from mcap.reader import make_reader

pytestmark = pytest.mark.ros

STARTED = re.compile(r"\[launch\] started (\S+) \(pid (\d+)\)")


@pytest.mark.timeout(120)
def test_kill_9_of_the_launcher_takes_every_node_with_it(tmp_path):
    bag = tmp_path / "run.mcap"
    log = (tmp_path / "launch.log").open("w")
    process = subprocess.Popen(
        [sys.executable, "-m", "juggler_bringup.cli", "launch", "line", "--record", str(bag),
         "--record-exclude", "/camera/.*"],
        env=ros_env(domain(60)), cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT,
        start_new_session=True)
    pids: dict[str, int] = {}
    try:
        deadline = time.monotonic() + 60
        text = ""
        while time.monotonic() < deadline:  # every node up, and the juggle started
            text = (tmp_path / "launch.log").read_text()
            pids = {name: int(pid) for name, pid in STARTED.findall(text)}
            if "ball released" in text and "subscribed to /joint_states" in text:
                break
            assert process.poll() is None, text[-3000:]
            time.sleep(0.2)
        assert set(pids) == {"recorder", "vision_node", "mirror_law_node", "camera_node",
                             "sim_node"}, text[-3000:]
        time.sleep(2.0)  # some juggling recorded
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=10)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and any(pid_alive(p) for p in pids.values()):
            time.sleep(0.1)
        left = {name: pid for name, pid in pids.items() if pid_alive(pid)}
        assert not left, f"orphans after kill -9 of the launcher: {left}"
    finally:
        for pid in [process.pid, *pids.values()]:  # never leave one behind
            if pid_alive(pid):
                subprocess.run(["kill", "-9", str(pid)], check=False)
        log.close()
    with bag.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None, "the bag was not closed"
    topics = {channel.topic: summary.statistics.channel_message_counts.get(channel_id, 0)
              for channel_id, channel in summary.channels.items()}
    assert topics.get("/joint_states", 0) > 100, topics
    assert topics.get("/ball/state", 0) > 10, topics
    assert not [t for t in topics if t.startswith("/camera/")], topics
