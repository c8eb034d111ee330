"""``juggler record``: record topics into a rosbag2-compatible MCAP file until Ctrl-C."""

from __future__ import annotations

import argparse

from juggler_bag.recorder_node import add_record_arguments, options_from_args

HELP = "record topics into a rosbag2-compatible .mcap (serialized, no deserialisation)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_record_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from juggler_bag.recorder import record

    return record(options_from_args(args), report=print)
