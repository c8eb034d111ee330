"""Every QoS profile of the juggler graph, named once. Nodes pass these in; nobody builds one.

The rule: **publishers offer the stronger policy** (reliable, so that reliable subscribers such
as RViz, robot_state_publisher, ros2_control controllers and the recorder match), **servo-rate
subscribers ask for the weaker one** (best effort, newest sample only: a late sample is worth
nothing to a servo, and a retransmission would only delay the next one). A best-effort
subscription matches a reliable publisher; the reverse does not.

=================  ===========  =============  ======================================
profile            reliability  history        used for
=================  ===========  =============  ======================================
``SERVO_PUBLISH``  reliable     keep last 1000 /joint_states, /joint_references,
                                               /<controller>/commands (publishers)
``SERVO_LATEST``   best effort  keep last 1    subscriptions to those in servo loops
``SENSOR_IMAGE``   best effort  keep last 5    camera Image and CameraInfo
                                               (= ``qos_profile_sensor_data``)
``BALL_STATE``     reliable     keep last 10   /ball/state, /ball/ground_truth
``EVENTS``         reliable     keep last 100  /impacts, /ball/apex (none lost)
``EXPOSURE``       reliable     keep last 10   sim/exposure/{ball,paddle} (sim → camera)
``DIAGNOSTICS``    reliable     keep last 10   /diagnostics
``MARKERS``        reliable     keep last 5    /markers (visualization_msgs/MarkerArray)
``CLOCK``          best effort  keep last 1    /clock (as rclpy's TimeSource subscribes)
``LIVE_VIEW``      best effort  keep last 10   the Foxglove bridge's subscriptions (a
                                               viewer never slows a publisher down)
=================  ===========  =============  ======================================

All are volatile.
"""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)


def _profile(reliability: ReliabilityPolicy, depth: int) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=reliability,
        durability=DurabilityPolicy.VOLATILE,
    )


RELIABLE = ReliabilityPolicy.RELIABLE
BEST_EFFORT = ReliabilityPolicy.BEST_EFFORT

SERVO_PUBLISH = _profile(RELIABLE, 1000)
"""Servo-rate publishers: joint states, joint references, ros2_control commands. 1000 samples
(1 s at 1 kHz) of history let a slow reliable reader (the recorder) catch up without loss: on
a loaded 2-core machine a normal-priority reader was seen to stall for 0.35 s, and 100 samples
lost half of the 1 kHz topics."""

SERVO_LATEST = _profile(BEST_EFFORT, 1)
"""Servo-rate subscriptions that only want the newest sample."""

SENSOR_IMAGE = _profile(BEST_EFFORT, 5)
"""Camera images and their CameraInfo (the same as ``rclpy.qos.qos_profile_sensor_data``)."""

BALL_STATE = _profile(RELIABLE, 10)
"""Ball estimates (/ball/state) and the simulator's ground truth (/ball/ground_truth)."""

EVENTS = _profile(RELIABLE, 100)
"""One message per event (impacts): deep enough that a slow subscriber loses none."""

EXPOSURE = _profile(RELIABLE, 10)
"""The simulated world's exposure triggers (the scene at each exposure instant, sim node →
camera node): a lost one would be a lost frame."""

DIAGNOSTICS = _profile(RELIABLE, 10)
"""/diagnostics (diagnostic_msgs/DiagnosticArray)."""

MARKERS = _profile(RELIABLE, 5)
"""/markers (visualization_msgs/MarkerArray) for RViz and Foxglove."""

CLOCK = _profile(BEST_EFFORT, 1)
"""/clock (rosgraph_msgs/Clock): what rclpy's TimeSource subscribes with."""

LIVE_VIEW = _profile(BEST_EFFORT, 10)
"""Subscriptions of a live viewer (the Foxglove bridge): best effort matches every publisher
and asks for no retransmission or acknowledgement, so a slow or remote viewer costs the graph's
publishers nothing but the copies it receives."""

PROFILES: dict[str, QoSProfile] = {
    "SERVO_PUBLISH": SERVO_PUBLISH,
    "SERVO_LATEST": SERVO_LATEST,
    "SENSOR_IMAGE": SENSOR_IMAGE,
    "BALL_STATE": BALL_STATE,
    "EVENTS": EVENTS,
    "EXPOSURE": EXPOSURE,
    "DIAGNOSTICS": DIAGNOSTICS,
    "MARKERS": MARKERS,
    "CLOCK": CLOCK,
    "LIVE_VIEW": LIVE_VIEW,
}
"""Every profile by name (for documentation and tests)."""


def describe(profile: QoSProfile) -> str:
    """``reliable, keep last 10, volatile``: one profile in words."""
    reliability = "reliable" if profile.reliability == RELIABLE else "best effort"
    durability = (
        "transient local" if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile"
    )
    return f"{reliability}, keep last {profile.depth}, {durability}"


# --------------------------------------------------------------------------- transport profile
SHM_SEGMENT_BYTES = 16 * 1024 * 1024
"""Shared-memory segment of a participant that publishes camera images (Fast DDS default:
512 KiB, which holds one 640x480 mono8 image: the next one evicts it, and every other message
of that process waits for space, see docs/interfaces.md "Timing")."""

SHM_PORT_QUEUE_CAPACITY = 4096
"""Descriptors a shared-memory listening port queues (Fast DDS default 512: 0.2 s of the
graph's ~2,300 msg/s for a recorder)."""

SHM_HEALTHY_CHECK_TIMEOUT_MS = 100
"""[ms] How long a process that opens another's shared-memory port for the first time waits
for the port's listeners to show they are alive (Fast DDS default 1000). A listener with no
traffic shows it every third of this (the port's creator's value), and the opener's participant
holds its send lock meanwhile: with the default, every publisher of the sim stalled 333 ms at
start-up in about one launch in four (docs/interfaces.md, "Timing"); with 100, 0 of 10 launches
(measured 2026-12-22). A listener starved for longer (a stopped process) has its port taken for
dead and replaced; it joins the new one when it runs again (measured: a listener stopped 5 s while
a new writer opened its port received from both writers afterwards, as with the default)."""

FASTDDS_PROFILE = f"""<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>juggler_shm</transport_id>
      <type>SHM</type>
      <segment_size>{SHM_SEGMENT_BYTES}</segment_size>
      <port_queue_capacity>{SHM_PORT_QUEUE_CAPACITY}</port_queue_capacity>
      <healthy_check_timeout_ms>{SHM_HEALTHY_CHECK_TIMEOUT_MS}</healthy_check_timeout_ms>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="juggler_large_data" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>juggler_shm</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
"""
"""Fast DDS XML profile: a large shared-memory transport first. rmw_fastrtps appends its own
transports after it (with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: the default SHM and a UDPv4
transport, multicast off, 127.0.0.1 as the initial peer), so discovery is unchanged and only
the segment and queue sizes and the health check's timeout differ."""

PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"


def use_large_data_transport() -> str | None:
    """Point Fast DDS at :data:`FASTDDS_PROFILE` for this process, unless the user chose a
    profiles file already (``FASTRTPS_DEFAULT_PROFILES_FILE``); call before ``rclpy.init``.

    For every process of the graph (:func:`juggler_core.ros.node_main.run_node` calls it, and
    the recorder and the Foxglove bridge): the image publisher and its readers need the segment
    and queue, and every process the shorter health check (:data:`SHM_HEALTHY_CHECK_TIMEOUT_MS`:
    a port's timeout is its creator's). Returns the file in use (None when not writable).
    """
    import os
    import tempfile
    import zlib
    from pathlib import Path

    if os.environ.get(PROFILE_ENV):
        return os.environ[PROFILE_ENV]
    folder = Path(os.environ.get("XDG_RUNTIME_DIR") or tempfile.gettempdir())
    path = folder / f"juggler_fastdds_{os.getuid()}_{zlib.crc32(FASTDDS_PROFILE.encode()):08x}.xml"
    try:
        if not path.exists() or path.read_text() != FASTDDS_PROFILE:
            partial = path.with_suffix(f".{os.getpid()}.tmp")
            partial.write_text(FASTDDS_PROFILE)
            partial.replace(path)
    except OSError:
        return None
    os.environ[PROFILE_ENV] = str(path)
    return str(path)
