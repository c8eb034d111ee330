"""``juggler launch [SYSTEM]``: run the ROS 2 node graph, one process per node, then summarise."""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import tempfile
from pathlib import Path

from juggler_core.errors import ParameterError
from juggler_core.params import parse_assignments

from juggler_bringup import launcher, options

HELP = "run the ROS 2 node graph (sim, vision, mirror-law control) as separate processes"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("system", nargs="?", default="spatial", choices=launcher.SYSTEMS,
                        help="which juggler (default spatial)")
    parser.add_argument("--law", default="original", choices=launcher.LAWS,
                        help="mirror law of the control node (line: original only)")
    options.add_balls_option(parser)
    parser.add_argument("--duration", type=options.positive_float, default=None, metavar="S",
                        help="stop after S seconds (default: run until SIGINT/SIGTERM)")
    parser.add_argument("--record", default=None, metavar="FILE.mcap", type=options.nonempty_text,
                        help="also run the recorder node, writing every topic to FILE.mcap (a "
                        "new file in an existing folder)")
    parser.add_argument("--record-exclude", default=None, metavar="REGEX",
                        type=options.nonempty_text,
                        help="with --record: leave out the topics matching REGEX (e.g. "
                        "'/camera/.*/image_raw')")
    parser.add_argument("--params", action="append", default=[], metavar="FILE",
                        type=options.nonempty_text,
                        help="extra ROS 2 params file for every node (after config/*.yaml; "
                        "repeatable)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="set a parameter of every node that declares it (vectors as "
                        "comma-separated lists); checked before any node starts")
    parser.add_argument("--no-sim", action="store_true",
                        help="start everything but the sim node (a real arm and cameras, or a "
                        "driver speaking docs/interfaces.md, take its place)")
    parser.add_argument("--domain-id", type=options.bounded_int(0, 101), default=None,
                        metavar="N", help="ROS_DOMAIN_ID of the nodes (default: inherited)")
    parser.add_argument("--stop-timeout", type=options.positive_float, default=3.0, metavar="S",
                        help="after SIGINT, wait S s before SIGTERM, then S s before SIGKILL")
    parser.add_argument("--foxglove", default=None, metavar="[HOST:]PORT",
                        help="also run the Foxglove bridge (juggler_foxglove) on this address "
                        "(HOST default 127.0.0.1); open ws://HOST:PORT in Foxglove")
    parser.add_argument("--transport", default="shm", metavar="shm|udp|tcp-tls|FILE.xml",
                        help="Fast DDS transport of every node (default shm; udp: UDPv4 only, "
                        "tcp-tls: TCP with TLS, see docs/hardware.md)")
    parser.add_argument("--json", action="store_true",
                        help="print the summary as one JSON object on the last line")


def plan_from_args(args: argparse.Namespace) -> launcher.GraphPlan:
    """The graph of ``args``, its whole configuration checked (nothing is started).

    Raises:
        ParameterError, ConfigFileError: one line, exit 2 (see launcher.graph_plan).
    """
    if args.system == "line" and args.law != "original":
        raise ParameterError("law", "the line juggler has only the original law")
    if args.record_exclude is not None and args.record is None:
        raise ParameterError("record-exclude", "needs --record")
    if args.record is not None:
        if importlib.util.find_spec("juggler_bag.recorder_node") is None:
            raise ParameterError("record", "the recorder node (juggler_bag) is not installed")
        launcher.check_record_path(args.record)
    return launcher.graph_plan(args.system, args.law, args.params, args.record,
                               sim=not args.no_sim, overrides=parse_assignments(args.set),
                               foxglove=args.foxglove, record_exclude=args.record_exclude,
                               balls=args.balls)


def run(args: argparse.Namespace) -> int:
    plan = plan_from_args(args)
    env = launcher.environment(domain_id=args.domain_id)
    profiles = tempfile.TemporaryDirectory(prefix="juggler_fastdds_")
    try:
        nodes = launcher.with_transport(plan.nodes, args.transport, env, Path(profiles.name))
    except BaseException:
        profiles.cleanup()
        raise
    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "AMENT_PREFIX_PATH"):
        if key in env:  # the launcher's own summary node follows the same rule
            os.environ[key] = env[key]
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    supervisor = launcher.Launcher(nodes, env, stop_timeout=args.stop_timeout)
    for note in getattr(args, "ros_notes", ()):
        supervisor.log(f"note: {note}")
    balls = f", {plan.balls} balls" if plan.balls > 1 else ""
    supervisor.log(f"{plan.system} juggler{balls}, {plan.law} law, domain "
                   f"{env.get('ROS_DOMAIN_ID', '0')}, transport {args.transport}, params "
                   f"{', '.join(str(p) for p in plan.params_files)}")
    collector = launcher.SummaryCollector(balls=plan.balls, phase_target=plan.phase_target)
    try:
        with launcher.SignalsToStop(supervisor):
            outcome = supervisor.run(args.duration)
    finally:
        collector.close()
        profiles.cleanup()
    figures = collector.summary()
    print("summary:")
    for line in launcher.format_summary(figures):
        print(f"  {line}")
    print(f"  stopped: {outcome.reason}")
    for node in outcome.nodes:
        if node.died or node.killed or node.returncode not in (0, None):
            state = "died" if node.died else "killed" if node.killed else "exited"
            print(f"  {node.name} (pid {node.pid}) {state}, exit code {node.returncode}")
    if args.json:
        figures["failed"] = outcome.failed
        figures["stop_reason"] = outcome.reason
        figures["pids"] = {node.name: node.pid for node in outcome.nodes}
        json.dump(figures, sys.stdout)
        sys.stdout.write("\n")
    return 1 if outcome.failed else 0
