"""``juggler demo``: the main job, and what ``make demo`` runs.

``juggler demo`` (mode ``graph``, the default) launches the spatial juggler on the ROS 2 graph
(sim, vision and mirror-law nodes as separate processes, over DDS on loopback) with the
recorder on, prints the launcher's summary, then plots the bag: ball height (estimate and
ground truth), apex per impact, the measured return map, joint references vs states and the
joint tracking error. ``juggler demo graph --balls 2`` juggles two balls (the two-juggle,
docs/two_juggle.md; spatial or planar): the summary gains each ball's apex and the relative
phase, the plots ``two_ball.png`` (both heights, each ball's apex, the phase per impact).
``juggler demo line`` runs the line juggler in-process instead.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from juggler_core.errors import ParameterError
from juggler_core.params import resolve

from juggler_bringup import launcher, options
from juggler_bringup.commands.bifurcation import plot as plot_bifurcation
from juggler_bringup.systems import line as line_system
from juggler_control import line_law
from juggler_core import registry

HELP = "the main job: juggle on the ROS 2 graph with recording, then plot the bag"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("mode", nargs="?", default="graph", choices=("graph", "line"),
                        help="graph: the ROS 2 node graph (default); line: the line juggler "
                        "in-process, ideal and servo tracking")
    parser.add_argument("--system", default="spatial", choices=launcher.SYSTEMS,
                        help="which juggler the graph runs (default spatial)")
    parser.add_argument("--law", default="original", choices=launcher.LAWS)
    parser.add_argument("--balls", type=int, default=1, metavar="N",
                        help="balls the graph juggles (default 1; 2: the two-juggle, spatial "
                        "or planar)")
    parser.add_argument("--duration", type=options.positive_float, default=30.0, metavar="S",
                        help="how long the graph juggles (default 30 s)")
    parser.add_argument("--out", default="demo_output", metavar="DIR",
                        help="folder for the bag and the plots (made if missing, in an "
                        "existing folder)")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def line_demo(out: str | Path, impacts: int = 40, bifurcation_steps: int = 400) -> list[str]:
    """Run the line juggler in both tracking modes, write four PNGs into ``out``.

    Returns the summary, one line per item (the command prints it).
    """
    plt = _pyplot()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    values = resolve(line_system.PARAMS, {})
    law_config, _ = line_system.configs(values)
    target = law_config.apex_height
    summary = [f"line juggler: target apex {target} m, kappa1 {law_config.kappa1} s^2/m^2, "
               f"restitution {law_config.restitution}"]
    runs = {}
    for tracking in ("ideal", "servo"):
        outcome, _ = line_system.run(values, tracking, impacts, None)
        runs[tracking] = outcome
        heights = np.array([impact.apex[-1] for impact in outcome.impacts])
        summary.append(f"  {tracking:5s}: {len(heights)} impacts, last apex {heights[-1]:.9f} m "
                       f"(error {heights[-1] - target:+.2e} m), "
                       f"lost: {outcome.reason if outcome.dropped else 'no'}")

    figure, axes = plt.subplots(figsize=(8, 4.5), dpi=110)
    for tracking, style in (("ideal", "o-"), ("servo", "x--")):
        heights = [impact.apex[-1] for impact in runs[tracking].impacts]
        axes.plot(range(1, len(heights) + 1), heights, style, markersize=4, label=tracking)
    axes.axhline(target, color="gray", linewidth=0.8, label="target apex")
    axes.set(xlabel="impact", ylabel="apex height [m]", title="Apex after each impact")
    axes.legend()
    axes.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(out / "line_apex.png")
    plt.close(figure)

    traced, _ = line_system.run(values, "servo", None, 6.0, trace=True)
    trace = traced.trace
    figure, axes = plt.subplots(figsize=(9, 4.5), dpi=110)
    axes.plot(trace[:, 0], trace[:, 1], label="ball")
    axes.plot(trace[:, 0], trace[:, 2], label="robot (servo)")
    axes.axhline(0.0, color="gray", linewidth=0.6, label="mirror plane")
    axes.set(xlabel="time [s]", ylabel="height [m]", title="Ball and robot, servo tracking")
    axes.legend()
    axes.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(out / "line_heights.png")
    plt.close(figure)

    figure, axes = plt.subplots(figsize=(6.5, 6), dpi=110)
    high = line_law.physical_interval(law_config)[1]
    grid = np.linspace(0.0, min(high, 2.5 * target), 400)
    axes.plot(grid, line_law.apex_map(law_config, grid), "k-", label="analytic (9)")
    axes.plot(grid, grid, color="gray", linewidth=0.6)
    worst = 0.0
    for start in (0.2, 0.5, 1.5, 2.0):
        outcome, _ = line_system.run({**values, "initial_height": start}, "ideal", 12, None)
        measured = np.concatenate([[start], [i.apex[-1] for i in outcome.impacts]])
        predicted = line_law.apex_map(law_config, measured[:-1])
        worst = max(worst, float(np.max(np.abs(measured[1:] / predicted - 1.0))))
        axes.plot(measured[:-1], measured[1:], "o", markersize=4,
                  label=f"simulated from {start} m")
    summary.append(f"  return map: simulated vs analytic (9), worst relative error {worst:.1e}")
    axes.set(xlabel="apex height b̄ₙ [m]", ylabel="next apex height b̄ₙ₊₁ [m]",
             title="Return map, ideal tracking")
    axes.legend(fontsize=8)
    axes.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(out / "line_return_map.png")
    plt.close(figure)

    threshold = line_law.period_doubling_threshold(law_config)
    loss = line_law.loss_threshold(law_config)
    diagram = line_system.bifurcation(values, "kappa1", 0.0, 1.15 * loss, bifurcation_steps,
                                      "ideal", "original", 0)
    plot_bifurcation(diagram, out / "line_bifurcation.png")
    lost = [v for v, d in zip(diagram["values"], diagram["dropped"], strict=True) if d]
    summary.append(f"  bifurcation: period doubling at kappa1 = {threshold:.5f}, analytic loss "
                   f"{loss:.5f}, first lost in the simulation at "
                   f"{lost[0] if lost else float('nan'):.5f} s^2/m^2")
    summary.append(f"  plots in {out}/: line_apex.png line_heights.png line_return_map.png "
                   "line_bifurcation.png")
    return summary


def check_graph_demo(system: str, law: str, duration: float, balls: int = 1) -> None:
    """Refuse a graph demo the launcher would refuse, before anything is made or started.

    Raises:
        ParameterError: ``duration`` not positive; ``balls``: a count the system does not
            offer (line: 1 only; spatial, planar: 1 or 2); ``law``: one the system lacks.
    """
    if not duration > 0:
        raise ParameterError("duration", "must be positive")
    registry.get(system, balls).check_law(law)


def launch_command(bag: str | Path, system: str, law: str, duration: float,
                   balls: int = 1) -> list[str]:
    """The ``juggler launch`` command line of a graph demo recording into ``bag``."""
    command = [sys.executable, "-m", "juggler_bringup.cli", "launch", system, "--law", law,
               "--duration", f"{duration:g}", "--record", str(bag)]
    return command + (["--balls", str(balls)] if balls != 1 else [])


def graph_demo(out: str | Path, system: str, law: str, duration: float, balls: int = 1) -> int:
    """Launch the graph (``balls`` balls) with recording into a new bag in ``out``, then plot
    it (with two balls: ``two_ball.png`` too).

    Returns the launcher's exit code (non-zero when a node died). Every run writes a new,
    time-stamped bag, so an earlier demo's recording is never overwritten.
    """
    from juggler_bringup.bag_plot import plot_bag

    check_graph_demo(system, law, duration, balls)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    juggle = f"juggle_{system}" + (f"_{balls}_balls" if balls != 1 else "")
    bag = out / f"{juggle}_{time.strftime('%Y%m%d-%H%M%S')}.mcap"
    returncode = subprocess.call(launch_command(bag, system, law, duration, balls))
    if not bag.exists():
        print(f"demo: no bag was written ({bag})", file=sys.stderr)
        return returncode or 1
    written, notes = plot_bag(bag, out)
    print(f"demo: bag {bag}")
    for note in notes:
        print(f"demo: note: {note}")
    print("demo: plots " + " ".join(str(path) for path in written))
    return returncode


def run(args: argparse.Namespace) -> int:
    if args.mode == "line" and args.balls != 1:
        raise ParameterError("balls", f"{args.balls}: the line demo juggles one ball (use "
                             "juggler demo graph --balls 2)")
    if args.mode == "graph":
        check_graph_demo(args.system, args.law, args.duration, args.balls)
    options.output_folder(args.out)
    if args.mode == "line":
        for line in line_demo(args.out):
            print(line)
        return 0
    for note in getattr(args, "ros_notes", ()):
        print(f"demo: note: {note}", file=sys.stderr)
    return graph_demo(args.out, args.system, args.law, args.duration, args.balls)
