"""``juggler play FILE.mcap``: republish a bag with the recorded QoS and timing."""

from __future__ import annotations

import argparse
import sys

from juggler_bag.player_node import add_play_arguments

HELP = "play a bag (.mcap) back: recorded QoS, recorded timing (log_time), optional /clock"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_play_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from juggler_bag.player_node import run_player

    return run_player(args, None, print, lambda line: print(line, file=sys.stderr))
