"""``juggler play FILE.mcap``: republish a bag with the recorded QoS and timing."""

from __future__ import annotations

import argparse
import sys

from juggler_bag.player_node import add_play_arguments

HELP = "play a bag (.mcap) back: recorded QoS, recorded timing (log_time), optional /clock"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_play_arguments(parser)
    parser.add_argument("--foxglove", default=None, metavar="[HOST:]PORT",
                        help="also run the Foxglove bridge on this address while playing "
                        "(HOST default 127.0.0.1); give it a --delay to connect")


def run(args: argparse.Namespace) -> int:
    from juggler_bag.player_node import run_player

    bridge = None
    if args.foxglove is not None:  # the bridge as its own process, next to the player
        from juggler_bringup import launcher

        bridge = launcher.Launcher([launcher.foxglove_node(args.foxglove)],
                                   launcher.environment(), out=sys.stderr)
        bridge.start()
    try:
        return run_player(args, None, print, lambda line: print(line, file=sys.stderr))
    finally:
        if bridge is not None:
            bridge.stop()
