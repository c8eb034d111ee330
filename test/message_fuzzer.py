"""The message fuzzer of test_hardening_messages.py, as a process of its own.

    python test/message_fuzzer.py --duration 4 --seed 15 --count 3000

Publishes random messages (seeded numpy generator) on every topic a node of the graph
subscribes, with NaN, infinities, huge and absurd values, wrong lengths, names, sizes,
encodings and stamps (now, or a nanosecond to years either way), each marked with the frame id
``fuzz``; prints the count sent per topic as one JSON line. Its own process, so that the test's
probe (recording every output at 1 kHz) cannot take its GIL time. ROS_DOMAIN_ID and
ROS_AUTOMATIC_DISCOVERY_RANGE come from the environment (the test's).
"""

from __future__ import annotations

import argparse
import copy
import faulthandler
import json
import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import Point32, PointStamped, PolygonStamped
from juggler_core.ros import qos
from juggler_core.spatial_arm import JOINT_NAMES
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import CameraInfo, Image, JointState

FUZZ = "fuzz"


def _deep(profile: QoSProfile) -> QoSProfile:
    """``profile`` (what the nodes' subscriptions need to match) with a history that holds
    every message of a run: a full history of unacknowledged samples would block a reliable
    writer (up to its max_blocking_time per message) and throttle the fuzz."""
    deep = copy.copy(profile)
    deep.depth = 5000
    return deep
NASTY = np.array([np.nan, np.inf, -np.inf, 1e308, -1e308, 1e6, -1e6, 1e3, 0.0, 0.5, -0.5])
FLOAT32_NASTY = np.array([np.nan, np.inf, -np.inf, 3e38, -3e38, 1e6, 0.0, 0.5, -0.5])


class Fuzzer:
    """Random messages for every subscribed topic, from a seeded generator."""

    def __init__(self, node: Node, seed: int = 15) -> None:
        self.rng = np.random.default_rng(seed)
        self.publishers = {
            "ball/state": node.create_publisher(Odometry, "ball/state", _deep(qos.BALL_STATE)),
            "joint_references": node.create_publisher(JointState, "joint_references",
                                                      _deep(qos.SERVO_PUBLISH)),
            "joint_states": node.create_publisher(JointState, "joint_states",
                                                  _deep(qos.SERVO_PUBLISH)),
            "sim/exposure/ball": node.create_publisher(PointStamped, "sim/exposure/ball",
                                                       _deep(qos.EXPOSURE)),
            "sim/exposure/paddle": node.create_publisher(PolygonStamped, "sim/exposure/paddle",
                                                         _deep(qos.EXPOSURE)),
        }
        for side in ("left", "right"):
            self.publishers[f"camera/{side}/image_raw"] = node.create_publisher(
                Image, f"camera/{side}/image_raw", _deep(qos.SENSOR_IMAGE))
            self.publishers[f"camera/{side}/camera_info"] = node.create_publisher(
                CameraInfo, f"camera/{side}/camera_info", _deep(qos.SENSOR_IMAGE))
        self.sent = dict.fromkeys(self.publishers, 0)
        self._offsets: dict[int, int] = {}

    # -- values ---------------------------------------------------------------------------
    def number(self, nasty: np.ndarray = NASTY) -> float:
        return self.numbers(1, nasty)[0]

    def numbers(self, count: int, nasty: np.ndarray = NASTY) -> list[float]:
        """``count`` numbers: 60 % from ``nasty``, the others plausible."""
        picked = self.rng.choice(nasty, size=count)
        plain = self.rng.normal(0.0, 3.0, size=count)
        return np.where(self.rng.random(count) < 0.6, picked, plain).tolist()

    def stamp(self, message) -> None:
        """Marks the message; its stamp is set when it is sent (:meth:`send`): now, or now
        plus a random offset (a nanosecond, a millisecond, a second, years, either way)."""
        message.header.frame_id = FUZZ
        offset = int(self.rng.choice([0, 1, -1, 10**6, -(10**9), 10**9, 10**15, 3 * 10**17]))
        self._offsets[id(message)] = offset * int(self.rng.integers(1, 4))

    def names(self) -> list[str]:
        if self.rng.random() < 0.7:
            return list(JOINT_NAMES)
        pool = [*JOINT_NAMES, "robot", "bar_joint", "", "yaw"]
        return [str(n) for n in self.rng.choice(pool, size=int(self.rng.integers(0, 5)))]

    # -- messages -------------------------------------------------------------------------
    def joint_state(self) -> JointState:
        message = JointState()
        self.stamp(message)
        message.name = self.names()
        count = len(message.name) if self.rng.random() < 0.8 else int(self.rng.integers(0, 5))
        message.position = self.numbers(count)
        message.velocity = self.numbers(count if self.rng.random() < 0.8 else 1)
        return message

    def odometry(self) -> Odometry:
        message = Odometry()
        self.stamp(message)
        pose, twist = message.pose.pose, message.twist.twist
        pose.position.x, pose.position.y, pose.position.z = self.numbers(3)
        twist.linear.x, twist.linear.y, twist.linear.z = self.numbers(3)
        message.pose.covariance = self.numbers(36)
        return message

    def trigger(self) -> PointStamped:
        message = PointStamped()
        self.stamp(message)
        message.point.x, message.point.y, message.point.z = self.numbers(3)
        return message

    def paddle(self) -> PolygonStamped:
        message = PolygonStamped()
        self.stamp(message)
        count = int(self.rng.choice([0, 2, 3, 4, 100]))
        message.polygon.points = [Point32(x=self.number(FLOAT32_NASTY),
                                          y=self.number(FLOAT32_NASTY),
                                          z=self.number(FLOAT32_NASTY)) for _ in range(count)]
        return message

    def image(self) -> Image:
        message = Image()
        self.stamp(message)
        message.width, message.height = (int(v) for v in self.rng.integers(0, 64, size=2))
        message.encoding = str(self.rng.choice(["mono8", "rgb8", "16UC1", "nonsense", ""]))
        message.step = int(self.rng.choice([message.width, 0, 3 * message.width, 10**6]))
        size = int(self.rng.choice([message.width * message.height, 0, 7]))
        message.data = self.rng.integers(0, 256, size=size, dtype=np.uint8).tobytes()
        return message

    def camera_info(self) -> CameraInfo:
        message = CameraInfo()
        self.stamp(message)
        message.width, message.height = (int(v) for v in self.rng.choice(
            [0, 1, 640, 480, 100000, 2**32 - 1], size=2))
        message.k = self.numbers(9)
        message.r = self.numbers(9)
        message.p = self.numbers(12)
        message.d = self.numbers(int(self.rng.integers(0, 6)))
        message.distortion_model = str(self.rng.choice(["plumb_bob", "", "x"]))
        return message

    def build(self, count: int) -> list[tuple[str, object]]:
        """``count`` messages, each for a random topic (built before they are sent)."""
        builders = {"ball/state": self.odometry, "joint_references": self.joint_state,
                    "joint_states": self.joint_state, "sim/exposure/ball": self.trigger,
                    "sim/exposure/paddle": self.paddle}
        messages = []
        for topic in self.rng.choice(list(self.publishers), size=count):
            build = builders.get(str(topic)) or (
                self.image if topic.endswith("image_raw") else self.camera_info)
            messages.append((str(topic), build()))
        return messages

    def send(self, topic: str, message: object) -> None:
        ns = time.time_ns() + self._offsets.get(id(message), 0)
        ns = min(max(ns, 0), 2**31 * 10**9 - 1)
        message.header.stamp.sec, message.header.stamp.nanosec = divmod(ns, 10**9)
        self.publishers[topic].publish(message)
        self.sent[topic] += 1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=4.0)
    parser.add_argument("--seed", type=int, default=15)
    parser.add_argument("--count", type=int, default=2000)
    parser.add_argument("--period", type=float, default=0.0005, help="pause between sends [s]")
    args = parser.parse_args()
    faulthandler.dump_traceback_later(60, repeat=True)  # where it is, should it ever hang
    rclpy.init(args=[])
    node = rclpy.create_node("message_fuzzer")
    try:
        began = time.monotonic()
        fuzzer = Fuzzer(node, args.seed)
        messages = fuzzer.build(args.count)
        built = time.monotonic()
        deadline = time.monotonic() + 10.0  # until every topic has its subscribers
        while time.monotonic() < deadline and not all(
                publisher.get_subscription_count() > 0 for publisher in fuzzer.publishers.values()):
            time.sleep(0.05)
        time.sleep(0.5)
        started = time.monotonic()
        matched = {topic: publisher.get_subscription_count()
                   for topic, publisher in fuzzer.publishers.items()}
        for topic, message in messages:
            if time.monotonic() - started >= args.duration:
                break
            fuzzer.send(topic, message)
            time.sleep(args.period)
        sent_s = time.monotonic() - started
        time.sleep(0.5)  # reliable messages still on their way
        print(json.dumps({"build_s": built - began, "wait_s": started - built,
                          "send_s": sent_s, "subscribers": matched}), file=sys.stderr)
        print(json.dumps(fuzzer.sent))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
