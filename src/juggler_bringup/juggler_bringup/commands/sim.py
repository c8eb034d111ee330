"""``juggler sim SYSTEM``: run one juggler in-process and report every impact."""

from __future__ import annotations

import argparse
import inspect

from juggler_core.errors import ParameterError

from juggler_bringup import options, systems
from juggler_bringup.analysis import progress

HELP = "simulate a juggler in-process (no ROS) and report its impacts"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("system", help="line | planar | spatial")
    options.add_tracking_option(parser, "ideal: the robot is exactly on the mirror-law "
                                "reference; servo: a PD + feed-forward servo at servo_rate "
                                "tracks it")
    options.add_law_option(parser)
    options.add_balls_option(parser)
    length = parser.add_mutually_exclusive_group()
    length.add_argument("--impacts", type=options.positive_int, default=None, metavar="N",
                        help="stop after N impacts (default 50)")
    length.add_argument("--duration", type=options.positive_float, default=None, metavar="S",
                        help="stop after S seconds of simulated time")
    options.add_run_options(parser, json_help="write one JSON object to stdout")


def run(args: argparse.Namespace) -> int:
    system = systems.load(args.system, args.balls)
    law = options.resolve_law(system, args.law)
    if args.impacts is not None and args.impacts < 1:
        raise ParameterError("impacts", "must be at least 1")
    if args.duration is not None and not 0 < args.duration < float("inf"):
        raise ParameterError("duration", "must be a positive, finite number of seconds")
    impacts = args.impacts if args.impacts is not None or args.duration is not None else 50
    values = options.resolve_values(system.PARAMS, args)
    # Progress (impacts) for long runs, when the system's simulate reports it (``progress``).
    hook = "progress" in inspect.signature(system.simulate).parameters
    with progress.bar(impacts if hook else None, f"sim {args.system}", "impact",
                      args.json or not hook) as bar:
        extra = {"progress": bar.callback} if hook else {}
        result = system.simulate(values, args.tracking, law, impacts, args.duration, args.seed,
                                 **extra)
    if args.json:
        options.write_json(result.to_json())
        return 0
    heights = result.apex_heights()
    print(f"{result.system} juggler, {law} law, {args.tracking} tracking: "
          f"{len(result.impacts)} impacts in {result.duration:.3f} s")
    if len(heights):
        tail = heights[-min(len(heights), 10):]
        print(f"apex height: last {heights[-1]:.6f} m, mean of last {len(tail)} "
              f"{tail.mean():.6f} m, spread {tail.std():.2e} m")
    for line in getattr(result, "summary_lines", list)():
        print(line)
    print("ball lost: " + (result.reason if result.dropped else "no"))
    return 0
