"""``juggler info FILE.mcap``: what ``ros2 bag info`` shows, read from the summary only."""

from __future__ import annotations

import argparse
import json
import sys

HELP = "describe a bag (.mcap): duration, start/end, messages, topics, types, compression"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE.mcap", help="the bag file")
    parser.add_argument("--json", action="store_true",
                        help="print the facts as JSON (no progress bar)")


def run(args: argparse.Namespace) -> int:
    from juggler_bag.info import bag_info, format_info

    info = bag_info(args.file, progress=not args.json)
    if args.json:
        print(json.dumps(info, indent=1))
    else:
        print(format_info(info))
    if info["truncated"]:
        print(f"juggler info: warning: {args.file} is truncated ({info['problem']}); "
              "the report covers the complete chunks", file=sys.stderr)
    for warning in info["warnings"]:
        print(f"juggler info: warning: {warning}", file=sys.stderr)
    return 0
