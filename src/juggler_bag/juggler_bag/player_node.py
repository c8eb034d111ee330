"""``player_node``: the player as a console script (``ros2 run juggler_bag player_node FILE``).

Takes the flags of ``juggler play`` plus ROS arguments (``--ros-args -r __node:=name``); stops
cleanly on SIGINT/SIGTERM; prints what it published; exit code 0, or 2 with one line on stderr
for bad arguments or a bag with nothing readable.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from juggler_core.errors import BagError


def add_play_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``juggler play`` (shared by the command and the node)."""
    parser.add_argument("file", metavar="FILE.mcap", help="the bag file")
    parser.add_argument("--rate", "-r", type=float, default=1.0, metavar="R",
                        help="playback speed factor (default 1.0)")
    parser.add_argument("--loop", "-l", action="store_true", help="play again and again")
    parser.add_argument("--topics", nargs="+", default=[], metavar="TOPIC",
                        help="play only these topics")
    parser.add_argument("--exclude", "-x", default=None, metavar="R",
                        help="do not play topics matching this regular expression")
    parser.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                        help="skip the first S seconds of the bag")
    parser.add_argument("--playback-duration", type=float, default=None, metavar="S",
                        help="play only S seconds of bag time")
    parser.add_argument("--delay", "-d", type=float, default=0.0, metavar="S",
                        help="wait S seconds (discovery) before the first message")
    parser.add_argument("--clock", nargs="?", type=float, const=40.0, default=None,
                        metavar="HZ", help="publish /clock with the bag time at HZ (default 40)")
    parser.add_argument("--remap", nargs="+", action="extend", default=[], metavar="FROM:=TO",
                        help="publish topic FROM as TO")
    parser.add_argument("--qos-profile-overrides-path", default=None, metavar="FILE",
                        help="YAML {topic: {reliability, durability, depth, ...}}: offer these "
                        "QoS instead of the ones chosen from the recorded offers")
    parser.add_argument("--start-paused", "-p", action="store_true",
                        help="wait for the ~/resume or ~/play_next service (std_srvs/Trigger) "
                        "before the first message; ~/pause, ~/toggle_paused, ~/is_paused too")


def options_from_args(args: argparse.Namespace) -> object:
    """argparse namespace -> :class:`~.player.PlayOptions` (BagError for bad values)."""
    from .player import PlayOptions, parse_remaps
    from .qos import read_qos_overrides

    options = PlayOptions(rate=args.rate, loop=args.loop, topics=tuple(args.topics),
                          exclude=args.exclude, start_offset=args.start_offset,
                          playback_duration=args.playback_duration, delay=args.delay,
                          clock_hz=args.clock, remap=parse_remaps(args.remap),
                          start_paused=args.start_paused,
                          qos_overrides=read_qos_overrides(args.qos_profile_overrides_path))
    options.check()
    return options


def report_lines(result: object, options: object) -> list[str]:
    """What a playback did, one line per topic, then /clock and the timing."""
    lines = []
    for topic, count in sorted(result.published.items()):
        target = options.remap.get(topic, topic)
        shown = topic if target == topic else f"{topic} -> {target}"
        lines.append(f"{shown}: {count} messages published")
    lines += [f"{topic}: skipped ({reason})" for topic, reason in sorted(result.skipped.items())]
    if result.clock_ticks:
        lines.append(f"/clock: {result.clock_ticks} messages published")
    if result.lateness_ns:
        lines.append(f"timing: lateness p50 {result.lateness_percentile(0.5):.3f} ms, "
                     f"p99 {result.lateness_percentile(0.99):.3f} ms, loops {result.loops}")
    return lines


def run_player(args: argparse.Namespace, ros_args: list[str] | None,
               out: Callable[[str], None], err: Callable[[str], None]) -> int:
    """Play as ``args`` say; ``out`` gets the report lines, ``err`` the warnings."""
    from .player import play

    options = options_from_args(args)
    result = play(args.file, options, ros_args=ros_args, log=err)
    for line in report_lines(result, options):
        out(line)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``player_node`` console script."""
    from rclpy.utilities import remove_ros_args

    full = list(sys.argv if argv is None else ["player_node", *argv])
    parser = argparse.ArgumentParser(prog="player_node", description=__doc__.splitlines()[0])
    add_play_arguments(parser)
    args = parser.parse_args(remove_ros_args(full)[1:])
    try:
        return run_player(args, full, print, lambda line: print(line, file=sys.stderr))
    except BagError as error:
        print(f"player_node: error: {error}", file=sys.stderr)
        return error.exit_code
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
