"""``juggler bifurcation SYSTEM``: the long-run behaviour of a juggler against one parameter."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from juggler_core.errors import ParameterError

from juggler_bringup import options

HELP = "bifurcation diagram of a juggler over one parameter, from the simulation (PNG)"

THRESHOLD_STYLES = {
    "stability_lower": ("tab:green", "fixed point appears"),
    "period_doubling": ("tab:orange", "period doubling"),
    "loss": ("tab:red", "ball lost (crisis)"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("system", help="line | planar | spatial")
    parser.add_argument("--param", required=True, help="the parameter to sweep (e.g. kappa1)")
    parser.add_argument("--from", dest="start", type=float, required=True, help="first value")
    parser.add_argument("--to", dest="stop", type=float, required=True, help="last value")
    parser.add_argument("--steps", type=int, default=200, help="number of values")
    parser.add_argument("--out", required=True, metavar="FILE.png", help="the diagram")
    options.add_tracking_option(parser)
    options.add_law_option(parser)
    options.add_run_options(parser)


def plot(diagram: dict[str, Any], path: str | Path) -> None:
    """Draw a ``bifurcation`` result: every kept apex per value, lost values, thresholds."""
    plt = options.pyplot()
    figure, axes = plt.subplots(figsize=(9, 5.5), dpi=120)
    xs, ys = [], []
    for value, points in zip(diagram["values"], diagram["apex"], strict=True):
        xs.extend([value] * len(points))
        ys.extend(points)
    axes.plot(xs, ys, ",", color="black", alpha=0.6, markersize=1)
    axes.scatter(xs, ys, s=0.3, color="black", label="apex after transients")
    lost = [v for v, d in zip(diagram["values"], diagram["dropped"], strict=True) if d]
    if lost:
        axes.scatter(lost, [0.0] * len(lost), marker="x", color="tab:red", s=12,
                     label="ball lost")
    for name, value in diagram.get("thresholds", {}).items():
        if diagram["values"][0] <= value <= diagram["values"][-1]:
            color, label = THRESHOLD_STYLES.get(name, ("tab:blue", name))
            axes.axvline(value, color=color, linestyle="--", linewidth=1,
                         label=f"{label}: {value:.4g}")
    if "target_apex" in diagram:
        axes.axhline(diagram["target_apex"], color="tab:blue", linewidth=0.6, alpha=0.5,
                     label="target apex")
    unit = f" [{diagram['unit']}]" if diagram.get("unit") else ""
    axes.set_xlabel(f"{diagram['param']}{unit}")
    axes.set_ylabel(diagram.get("quantity", "apex height [m]"))
    axes.set_title(f"{diagram['system']} juggler, {diagram['law']} law, "
                   f"{diagram['tracking']} tracking")
    axes.legend(loc="upper left", fontsize=8)
    axes.grid(alpha=0.3)
    options.save_figure(figure, path)


def run(args: argparse.Namespace) -> int:
    system, analysis = options.load_analysis(args.system, "bifurcation")
    law = options.resolve_law(system, args.law)
    if args.steps < 2:
        raise ParameterError("steps", "must be at least 2")
    if not args.start < args.stop:
        raise ParameterError("from", "must be below --to")
    values = options.resolve_values(system.PARAMS, args)
    diagram = analysis(values, args.param, args.start, args.stop, args.steps, args.tracking,
                       law, args.seed)
    plot(diagram, args.out)
    if args.json:
        options.write_json(diagram)
    else:
        lost = sum(diagram["dropped"])
        print(f"{diagram['system']} bifurcation over {args.param}: {args.steps} values, "
              f"{lost} lost the ball; wrote {args.out}")
        for name, value in diagram.get("thresholds", {}).items():
            print(f"  {name}: {value:.6g}")
    return 0
