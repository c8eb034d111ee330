"""``juggler plot FILE.mcap --out DIR``: PNG figures of a recorded run."""

from __future__ import annotations

import argparse
import json

HELP = "plot a recorded run: ball height, apex per impact, return map, joint tracking"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE.mcap", help="the bag file")
    parser.add_argument("--out", required=True, metavar="DIR", help="directory for the PNGs")
    parser.add_argument("--json", action="store_true",
                        help="print {written, notes} as JSON (no progress bar)")


def run(args: argparse.Namespace) -> int:
    from juggler_bringup.bag_plot import plot_bag

    written, notes = plot_bag(args.file, args.out, progress=not args.json)
    if args.json:
        print(json.dumps({"written": [str(p) for p in written], "notes": notes}, indent=1))
        return 0
    for note in notes:
        print(f"note: {note}")
    for path in written:
        print(path)
    return 0
