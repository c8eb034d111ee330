"""PolledSubscription.take_latest: the newest sample, in one take when the QoS keeps one.

A publisher and a polled subscription in one process (one participant, on the session's
loopback domain): five messages are published, then ``take_latest`` must return the fifth,
both for a keep-last-1 subscription (``qos.SERVO_LATEST``: a single take) and for a deeper
one (``qos.BALL_STATE``: the queue drained), and nothing more after it.
"""

from __future__ import annotations

import time

import pytest
import rclpy
from graph_harness import domain
from juggler_core.ros import qos
from juggler_core.ros.polled import PolledSubscription
from sensor_msgs.msg import JointState

pytestmark = pytest.mark.ros

DOMAIN_INDEX = 19  # graph_harness.domain(19): this file's own domain
MESSAGES = 5


@pytest.fixture
def node():
    context = rclpy.Context()
    rclpy.init(args=[], context=context, domain_id=domain(DOMAIN_INDEX),
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("polled_probe", context=context)
    yield node
    node.destroy_node()
    rclpy.shutdown(context=context)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("profile", ["SERVO_LATEST", "BALL_STATE"])
def test_take_latest_returns_the_newest_sample_and_then_none(node, profile):
    subscription = PolledSubscription(node, JointState, "polled", getattr(qos, profile))
    publisher = node.create_publisher(JointState, "polled", qos.SERVO_PUBLISH)
    deadline = time.monotonic() + 20.0
    while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert publisher.get_subscription_count() == 1, "the subscription was never matched"
    for index in range(MESSAGES):
        publisher.publish(JointState(name=["joint"], position=[float(index)]))
    newest = float(MESSAGES - 1)
    taken = None
    while time.monotonic() < deadline:  # delivery is asynchronous: until the newest is in
        latest = subscription.take_latest()
        taken = latest if latest is not None else taken
        if taken is not None and taken[0].position[0] == newest:
            break
        time.sleep(0.01)
    assert taken is not None and taken[0].position[0] == newest, taken
    assert taken[1] > 0, "no receive time"
    assert subscription.take_latest() is None
