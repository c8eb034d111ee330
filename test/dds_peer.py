"""A small DDS participant for the transport tests, run as its own process (often inside a
network namespace): it publishes or listens on one std_msgs/String topic and prints JSON.

    python test/dds_peer.py publish TOPIC SECONDS TEXT     # publishes TEXT-<n> at 20 Hz
    python test/dds_peer.py listen TOPIC SECONDS           # prints {"received": [...]}

Its Fast DDS profile and discovery come from the environment the test gives it.
"""

from __future__ import annotations

import json
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String


def main() -> int:
    mode, topic, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    rclpy.init(args=[], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node(f"dds_peer_{mode}")
    qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    received: list[str] = []
    deadline = time.monotonic() + seconds
    if mode == "publish":
        text = sys.argv[4]
        publisher = node.create_publisher(String, topic, qos)
        count = 0
        while time.monotonic() < deadline:
            publisher.publish(String(data=f"{text}-{count}"))
            count += 1
            rclpy.spin_once(node, timeout_sec=0.05)
        print(json.dumps({"published": count, "matched": publisher.get_subscription_count()}))
    else:
        node.create_subscription(String, topic, lambda m: received.append(m.data), qos)
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        print(json.dumps({"received": received}))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
