"""Every QoS profile of the juggler graph, named once. Nodes pass these in; nobody builds one.

The rule: **publishers offer the stronger policy** (reliable, so that reliable subscribers such
as RViz, robot_state_publisher, ros2_control controllers and the recorder match), **servo-rate
subscribers ask for the weaker one** (best effort, newest sample only: a late sample is worth
nothing to a servo, and a retransmission would only delay the next one). A best-effort
subscription matches a reliable publisher; the reverse does not.

=================  ===========  =============  ======================================
profile            reliability  history        used for
=================  ===========  =============  ======================================
``SERVO_PUBLISH``  reliable     keep last 100  /joint_states, /joint_references,
                                               /<controller>/commands (publishers)
``SERVO_LATEST``   best effort  keep last 1    subscriptions to those in servo loops
``SENSOR_IMAGE``   best effort  keep last 5    camera Image and CameraInfo
                                               (= ``qos_profile_sensor_data``)
``BALL_STATE``     reliable     keep last 10   /ball/state, /ball/ground_truth
``EVENTS``         reliable     keep last 100  /impacts, /ball/apex (none lost)
``DIAGNOSTICS``    reliable     keep last 10   /diagnostics
``MARKERS``        reliable     keep last 5    /markers (visualization_msgs/MarkerArray)
``CLOCK``          best effort  keep last 1    /clock (as rclpy's TimeSource subscribes)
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

SERVO_PUBLISH = _profile(RELIABLE, 100)
"""Servo-rate publishers: joint states, joint references, ros2_control commands. 100 samples
(0.1 s at 1 kHz) of history let a slow reliable reader (the recorder) catch up without loss."""

SERVO_LATEST = _profile(BEST_EFFORT, 1)
"""Servo-rate subscriptions that only want the newest sample."""

SENSOR_IMAGE = _profile(BEST_EFFORT, 5)
"""Camera images and their CameraInfo (the same as ``rclpy.qos.qos_profile_sensor_data``)."""

BALL_STATE = _profile(RELIABLE, 10)
"""Ball estimates (/ball/state) and the simulator's ground truth (/ball/ground_truth)."""

EVENTS = _profile(RELIABLE, 100)
"""One message per event (impacts): deep enough that a slow subscriber loses none."""

DIAGNOSTICS = _profile(RELIABLE, 10)
"""/diagnostics (diagnostic_msgs/DiagnosticArray)."""

MARKERS = _profile(RELIABLE, 5)
"""/markers (visualization_msgs/MarkerArray) for RViz and Foxglove."""

CLOCK = _profile(BEST_EFFORT, 1)
"""/clock (rosgraph_msgs/Clock): what rclpy's TimeSource subscribes with."""

PROFILES: dict[str, QoSProfile] = {
    "SERVO_PUBLISH": SERVO_PUBLISH,
    "SERVO_LATEST": SERVO_LATEST,
    "SENSOR_IMAGE": SENSOR_IMAGE,
    "BALL_STATE": BALL_STATE,
    "EVENTS": EVENTS,
    "DIAGNOSTICS": DIAGNOSTICS,
    "MARKERS": MARKERS,
    "CLOCK": CLOCK,
}
"""Every profile by name (for documentation and tests)."""


def describe(profile: QoSProfile) -> str:
    """``reliable, keep last 10, volatile``: one profile in words."""
    reliability = "reliable" if profile.reliability == RELIABLE else "best effort"
    durability = (
        "transient local" if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile"
    )
    return f"{reliability}, keep last {profile.depth}, {durability}"
