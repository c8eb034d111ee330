"""``juggler info FILE.mcap``: what ``ros2 bag info`` shows, read from the summary only."""

from __future__ import annotations

import argparse
import sys

from juggler_bag.info import bag_info, format_info

HELP = "describe a bag (.mcap): duration, start/end, messages, topics, types, compression"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE.mcap", help="the bag file")


def run(args: argparse.Namespace) -> int:
    info = bag_info(args.file)
    print(format_info(info))
    if info["truncated"]:
        print(f"juggler info: warning: {args.file} is truncated ({info['problem']}); "
              "the report covers the complete chunks", file=sys.stderr)
    return 0
