"""``juggler recheck FILE.mcap``: run the mirror-law node's ticks of a recorded run again."""

from __future__ import annotations

import argparse

from juggler_core.errors import ParameterError
from juggler_core.params import parse_assignments

from juggler_bringup import launcher, options
from juggler_bringup.recheck import bag_balls, mirror_law_values, recheck
from juggler_core import registry

HELP = ("run the recorded mirror-law ticks of a bag again offline (same code, same inputs) and "
        "compare with the recorded references")
TOLERANCE = 1e-9  # [rad or m]: same code, same inputs: round-off only


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE.mcap", help="a bag of the graph (juggler launch "
                        "--record)")
    parser.add_argument("--system", default="spatial", choices=launcher.SYSTEMS,
                        help="the recorded system (default spatial)")
    parser.add_argument("--law", default="original", choices=launcher.LAWS)
    parser.add_argument("--balls", type=int, default=None, metavar="N",
                        help="balls of the run (default: from the bag's topics, "
                        "/ball_<i>/state for several balls)")
    parser.add_argument("--params", action="append", default=[], metavar="FILE",
                        help="the extra params files of the run (as for juggler launch)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="the --set values of the run")
    parser.add_argument("--json", action="store_true", help="the figures as one JSON object")


def run(args: argparse.Namespace) -> int:
    overrides = parse_assignments(args.set)
    if "balls" in overrides:
        raise ParameterError("balls", "is given by --balls (or read from the bag), not by --set")
    if args.balls is not None:
        registry.get(args.system, args.balls)  # a count the system offers, or one line
    recorded = bag_balls(args.file)
    if args.balls is not None and args.balls != recorded:
        raise ParameterError("balls", f"{args.balls} given, but {args.file} holds the "
                             f"estimates of {recorded} ball{'s' if recorded > 1 else ''}")
    values = mirror_law_values(args.system, args.law, tuple(args.params), overrides,
                               balls=recorded)
    result = recheck(args.file, values)
    agree = (result.ticks > 0 and result.max_position_difference <= TOLERANCE
             and result.max_velocity_difference <= TOLERANCE)
    figures = {"balls": result.balls, "ticks_compared": result.ticks,
               "estimates_used": result.estimates_used,
               "max_position_difference": result.max_position_difference,
               "max_velocity_difference": result.max_velocity_difference,
               "worst_tick_ns": result.worst_tick_ns, "agree": agree, "tolerance": TOLERANCE,
               "holes": result.holes, "ticks_skipped": result.ticks_skipped,
               "joint_state_gaps": result.joint_state_gaps}
    if args.json:
        options.write_json(figures)
    else:
        options.print_figures(figures)
    return 0 if agree else 1
