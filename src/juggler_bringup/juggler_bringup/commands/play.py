"""``juggler play FILE.mcap``: republish a bag with the recorded QoS and timing."""

from __future__ import annotations

import argparse
import sys

from juggler_bringup.bag.player import PlayOptions, parse_remaps

HELP = "play a bag (.mcap) back: recorded QoS, recorded timing (log_time), optional /clock"


def add_arguments(parser: argparse.ArgumentParser) -> None:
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
    parser.add_argument("--foxglove", default=None, metavar="[HOST:]PORT",
                        help="also run the Foxglove bridge on this address while playing "
                        "(HOST default 127.0.0.1); give it a --delay to connect")


def run(args: argparse.Namespace) -> int:
    from juggler_bringup.bag.player import play

    options = PlayOptions(rate=args.rate, loop=args.loop, topics=tuple(args.topics),
                          exclude=args.exclude, start_offset=args.start_offset,
                          playback_duration=args.playback_duration, delay=args.delay,
                          clock_hz=args.clock, remap=parse_remaps(args.remap))
    bridge = None
    if args.foxglove is not None:  # the bridge as its own process, next to the player
        from juggler_bringup import launcher

        bridge = launcher.Launcher([launcher.foxglove_node(args.foxglove)],
                                   launcher.environment(), out=sys.stderr)
        bridge.start()
    try:
        result = play(args.file, options, log=lambda line: print(line, file=sys.stderr))
    finally:
        if bridge is not None:
            bridge.stop()
    for topic, count in sorted(result.published.items()):
        target = options.remap.get(topic, topic)
        shown = topic if target == topic else f"{topic} -> {target}"
        print(f"{shown}: {count} messages published")
    for topic, reason in sorted(result.skipped.items()):
        print(f"{topic}: skipped ({reason})")
    if result.clock_ticks:
        print(f"/clock: {result.clock_ticks} messages published")
    if result.lateness_ns:
        print(f"timing: lateness p50 {result.lateness_percentile(0.5):.3f} ms, "
              f"p99 {result.lateness_percentile(0.99):.3f} ms, loops {result.loops}")
    return 0
