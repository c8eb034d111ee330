"""``recorder_node``: the recorder as a node of the graph (``juggler launch --record``).

Takes the flags of ``juggler record`` plus ROS arguments (``--ros-args -r __node:=name``); stops
cleanly on SIGINT/SIGTERM with a complete, indexed file; exit code 0, or 2 with one line on
stderr for bad arguments, an unwritable path or a write error (disk full).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

from juggler_core.errors import BagError

from .select import TopicSelection
from .writer import COMPRESSIONS


def add_record_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``juggler record`` (shared by the command and the node)."""
    parser.add_argument("topics", nargs="*", metavar="TOPIC", help="topics to record")
    parser.add_argument("--all", "-a", dest="all_topics", action="store_true",
                        help="record every topic (hidden topics excluded)")
    parser.add_argument("--regex", "-e", default=None, metavar="R",
                        help="also record topics matching this regular expression")
    parser.add_argument("--exclude", "-x", default=None, metavar="R",
                        help="never record topics matching this regular expression")
    parser.add_argument("-o", "--output", default=None, metavar="FILE.mcap",
                        help="bag file to create (default rosbag2_<date>-<time>.mcap); "
                        "with splitting, FILE_0.mcap, FILE_1.mcap, ...")
    parser.add_argument("--compression", choices=sorted(COMPRESSIONS), default="none",
                        help="chunk compression (default none, as rosbag2)")
    parser.add_argument("--max-bag-size", type=int, default=0, metavar="BYTES",
                        help="split when a file reaches BYTES (0: never; minimum 1024)")
    parser.add_argument("--qos-profile-overrides-path", default=None, metavar="FILE",
                        help="YAML {topic: {history, depth, reliability, durability, ...}}: "
                        "subscribe with these QoS instead of the ones adapted to the offers")
    parser.add_argument("--snapshot-mode", action="store_true",
                        help="keep the newest messages (--max-cache-size) in memory and write "
                        "them only when the ~/snapshot service (std_srvs/Trigger) is called")
    parser.add_argument("--max-cache-size", type=int, default=100 * 1024 * 1024,
                        metavar="BYTES", help="snapshot mode: bytes kept (default 100 MiB)")
    parser.add_argument("--max-bag-duration", type=float, default=0.0,
                        metavar="S", help="split when a file spans S seconds (0: never)")


def options_from_args(args: argparse.Namespace) -> object:
    """argparse namespace -> :class:`~.recorder.RecordOptions`."""
    from .qos import read_qos_overrides
    from .recorder import RecordOptions

    if args.max_bag_size < 0:
        raise BagError(f"--max-bag-size must be >= 0 (got {args.max_bag_size})")
    if not math.isfinite(args.max_bag_duration) or args.max_bag_duration < 0:
        raise BagError(f"--max-bag-duration must be a finite number >= 0 (got "
                       f"{args.max_bag_duration})")
    if args.snapshot_mode and args.max_cache_size <= 0:
        raise BagError(f"--max-cache-size must be > 0 in snapshot mode (got "
                       f"{args.max_cache_size})")
    return RecordOptions(
        output=args.output,
        selection=TopicSelection(tuple(args.topics), args.all_topics, args.regex, args.exclude),
        compression=args.compression, max_bag_size=args.max_bag_size,
        max_bag_duration=args.max_bag_duration,
        qos_overrides=read_qos_overrides(args.qos_profile_overrides_path),
        snapshot_bytes=args.max_cache_size if args.snapshot_mode else 0)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``recorder_node`` console script."""
    from rclpy.utilities import remove_ros_args

    from .recorder import record

    full = list(sys.argv if argv is None else ["recorder_node", *argv])
    parser = argparse.ArgumentParser(prog="recorder_node", description=__doc__.splitlines()[0])
    add_record_arguments(parser)
    args = parser.parse_args(remove_ros_args(full)[1:])
    try:
        return record(options_from_args(args), ros_args=full)
    except KeyboardInterrupt:
        return 130
    except BagError as error:
        print(f"recorder_node: error: {error}", file=sys.stderr)
        return error.exit_code


if __name__ == "__main__":
    sys.exit(main())
