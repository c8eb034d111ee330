"""``juggler plot FILE.mcap --out DIR``: PNG figures of a recorded run."""

from __future__ import annotations

import argparse

from juggler_bringup.bag_plot import plot_bag

HELP = "plot a recorded run: ball height, apex per impact, return map, joint tracking"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE.mcap", help="the bag file")
    parser.add_argument("--out", required=True, metavar="DIR", help="directory for the PNGs")


def run(args: argparse.Namespace) -> int:
    written, notes = plot_bag(args.file, args.out)
    for note in notes:
        print(f"note: {note}")
    for path in written:
        print(path)
    return 0
