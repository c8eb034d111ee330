"""``juggler sim SYSTEM``: run one juggler in-process and report every impact."""

from __future__ import annotations

import argparse
import json
import sys

from juggler_core.errors import ParameterError

from juggler_bringup import systems
from juggler_bringup.options import add_param_options, resolve_values

HELP = "simulate a juggler in-process (no ROS) and report its impacts"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("system", help="line | planar | spatial")
    parser.add_argument("--tracking", choices=("ideal", "servo"), default="ideal",
                        help="ideal: the robot is exactly on the mirror-law reference; "
                        "servo: a PD + feed-forward servo at servo_rate tracks it")
    parser.add_argument("--law", default=None, help="mirror law: original | modified")
    length = parser.add_mutually_exclusive_group()
    length.add_argument("--impacts", type=int, default=None, help="stop after N impacts")
    length.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    add_param_options(parser)
    parser.add_argument("--json", action="store_true", help="write one JSON object to stdout")


def run(args: argparse.Namespace) -> int:
    system = systems.load(args.system)
    law = args.law or system.LAWS[0]
    if law not in system.LAWS:
        raise ParameterError("law", f"'{law}' is not one of {', '.join(system.LAWS)}")
    if args.impacts is not None and args.impacts < 1:
        raise ParameterError("impacts", "must be at least 1")
    if args.duration is not None and args.duration <= 0:
        raise ParameterError("duration", "must be positive")
    impacts = args.impacts if args.impacts is not None or args.duration is not None else 50
    values = resolve_values(system.PARAMS, args)
    result = system.simulate(values, args.tracking, law, impacts, args.duration, args.seed)
    if args.json:
        json.dump(result.to_json(), sys.stdout)
        sys.stdout.write("\n")
        return 0
    heights = result.apex_heights()
    print(f"{result.system} juggler, {law} law, {args.tracking} tracking: "
          f"{len(result.impacts)} impacts in {result.duration:.3f} s")
    if len(heights):
        tail = heights[-min(len(heights), 10):]
        print(f"apex height: last {heights[-1]:.6f} m, mean of last {len(tail)} "
              f"{tail.mean():.6f} m, spread {tail.std():.2e} m")
    print("ball lost: " + (result.reason if result.dropped else "no"))
    return 0
