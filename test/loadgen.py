"""Deterministic test traffic for the recorder and player (tests, benchmarks).

``python test/loadgen.py --topic /a sensor_msgs/msg/JointState --count 1000
--rate 1000`` waits for ``--subscribers`` matched subscriptions on every topic, publishes
``--count`` messages per topic (round robin, paced on absolute deadlines, or as fast as possible
with ``--rate 0``) and prints one JSON line: ``{"published": {topic: n}, "seconds": s}``.
Message ``i`` carries ``i`` (:func:`expected_fields` says where), so a reader can check every
message. SIGINT/SIGTERM stop it early (the JSON still reports what was published).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections.abc import Sequence

SUPPORTED = ("sensor_msgs/msg/JointState", "std_msgs/msg/String", "nav_msgs/msg/Odometry",
             "std_msgs/msg/Float64MultiArray")


def make_message(type_name: str, index: int) -> object:
    """Message ``index`` of the deterministic sequence of ``type_name`` (an rclpy object)."""
    sec, nsec = divmod(index * 1_000_000, 1_000_000_000)
    if type_name == "sensor_msgs/msg/JointState":
        from sensor_msgs.msg import JointState

        msg = JointState(name=[f"j{k}" for k in range(6)],
                         position=[index + 0.1 * k for k in range(6)],
                         velocity=[-float(index)] * 6, effort=[])
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
        msg.header.frame_id = "world"
        return msg
    if type_name == "std_msgs/msg/String":
        from std_msgs.msg import String

        return String(data=f"message {index}")
    if type_name == "nav_msgs/msg/Odometry":
        from nav_msgs.msg import Odometry

        msg = Odometry()
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
        msg.header.frame_id = "world"
        msg.child_frame_id = "ball"
        msg.pose.pose.position.z = float(index)
        msg.twist.twist.linear.z = -float(index)
        return msg
    if type_name == "std_msgs/msg/Float64MultiArray":
        from std_msgs.msg import Float64MultiArray

        return Float64MultiArray(data=[float(index), 1.0, 2.0])
    raise ValueError(f"loadgen does not publish {type_name}")


def expected_index(type_name: str, decoded: object) -> int:
    """The index ``i`` carried by a decoded message (mcap_ros2 or rclpy object)."""
    if type_name == "sensor_msgs/msg/JointState":
        return round(decoded.position[0])
    if type_name == "std_msgs/msg/String":
        return int(decoded.data.split()[1])
    if type_name == "nav_msgs/msg/Odometry":
        return round(decoded.pose.pose.position.z)
    if type_name == "std_msgs/msg/Float64MultiArray":
        return round(decoded.data[0])
    raise ValueError(type_name)


def main(argv: Sequence[str] | None = None) -> int:
    """Publish the sequence; print the JSON report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--topic", nargs=2, action="append", metavar=("NAME", "TYPE"),
                        required=True)
    parser.add_argument("--count", type=int, default=100, help="messages per topic")
    parser.add_argument("--rate", type=float, default=100.0,
                        help="messages per second over all topics (0: flood)")
    parser.add_argument("--best-effort", action="store_true")
    parser.add_argument("--transient-local", action="store_true")
    parser.add_argument("--depth", type=int, default=1000)
    parser.add_argument("--subscribers", default="1",
                        help="wait for this many matched subscriptions per topic (one number, "
                        "or one per --topic, comma-separated)")
    parser.add_argument("--wait", type=float, default=20.0, help="give up waiting after S")
    parser.add_argument("--linger", type=float, default=0.5,
                        help="stay up S seconds after the last message (reliable delivery)")
    args = parser.parse_args(argv)

    import rclpy
    from juggler_bag.recorder import import_message_type
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    rclpy.init(signal_handler_options=rclpy.SignalHandlerOptions.NO)
    node = rclpy.create_node("juggler_loadgen")
    qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=args.depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if args.best_effort
        else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if args.transient_local
        else DurabilityPolicy.VOLATILE)
    publishers = [(name, type_name, node.create_publisher(import_message_type(type_name),
                                                          name, qos))
                  for name, type_name in args.topic]
    published = {name: 0 for name, _, _ in publishers}
    wanted = [int(n) for n in args.subscribers.split(",")]
    wanted = wanted * len(publishers) if len(wanted) == 1 else wanted
    deadline = time.monotonic() + args.wait
    while not stop and any(p.get_subscription_count() < n
                           for (_, _, p), n in zip(publishers, wanted, strict=True)):
        if time.monotonic() > deadline:
            print(json.dumps({"published": published, "seconds": 0.0,
                              "error": "no subscriber"}), flush=True)
            node.destroy_node()
            rclpy.try_shutdown()
            return 1
        time.sleep(0.01)
    messages = [[make_message(t, i) for i in range(args.count)] for _, t, _ in publishers]
    period = 1.0 / args.rate if args.rate > 0 else 0.0
    start = time.monotonic()
    sent = 0
    for i in range(args.count):
        for (name, _, publisher), sequence in zip(publishers, messages, strict=True):
            if stop:
                break
            if period:
                delay = start + sent * period - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            publisher.publish(sequence[i])
            published[name] += 1
            sent += 1
    seconds = time.monotonic() - start
    end = time.monotonic() + args.linger
    while not stop and time.monotonic() < end:
        time.sleep(0.02)
    print(json.dumps({"published": published, "seconds": seconds}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
