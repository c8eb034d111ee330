"""``juggler bifurcation SYSTEM``: the long-run behaviour of a juggler against one parameter
(:mod:`juggler_bringup.analysis.bifurcation`), with the analytic thresholds drawn."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from juggler_core.errors import ParameterError

from juggler_bringup import options
from juggler_bringup.analysis import bifurcation as analysis
from juggler_bringup.analysis import progress
from juggler_bringup.commands.basin import add_sweep_options

HELP = "bifurcation diagram of a juggler over one parameter, from the simulation (PNG)"

#: How each analytic threshold is drawn: colour and what happens there.
THRESHOLD_STYLES = {
    "stability_lower": ("tab:green", "fixed point becomes stable (λ = 1)"),
    "period_doubling": ("tab:orange", "period doubling (flip, λ = −1)"),
    "flip_a_equals_2_minus_d": ("tab:purple", "flip of the horizontal block (a = 2 − d)"),
    "neimark_sacker": ("tab:cyan", "Neimark–Sacker (complex |λ| = 1)"),
    "loss": ("tab:red", "ball lost (boundary crisis)"),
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
    add_sweep_options(parser)
    options.add_run_options(parser)


def plot(diagram: dict[str, Any], path: str | Path) -> None:
    """Draw a ``bifurcation`` result: every kept apex per value, lost values, thresholds."""
    plt = options.pyplot()
    figure, axes = plt.subplots(figsize=(9, 5.5), dpi=120)
    xs, ys = [], []
    for value, points in zip(diagram["values"], diagram["apex"], strict=True):
        xs.extend([value] * len(points))
        ys.extend(points)
    axes.scatter(xs, ys, s=0.6, color="black", linewidths=0,
                 label=f"apexes after transients (last {diagram.get('kept', '')} of "
                 f"{diagram.get('impacts', '')} impacts)")
    lost = [v for v, d in zip(diagram["values"], diagram["dropped"], strict=True) if d]
    if lost:
        bottom = min(ys) if ys else 0.0
        axes.scatter(lost, [bottom] * len(lost), marker="|", color="tab:red", s=30,
                     label=f"ball lost ({len(lost)} values)")
    for name, value in diagram.get("thresholds", {}).items():
        if diagram["values"][0] <= value <= diagram["values"][-1]:
            color, label = THRESHOLD_STYLES.get(name, ("tab:blue", name))
            axes.axvline(value, color=color, linestyle="--", linewidth=1.2,
                         label=f"{label}: {value:.4g} (analytic)")
    if "target_apex" in diagram:
        axes.axhline(diagram["target_apex"], color="tab:blue", linewidth=0.8, alpha=0.6,
                     label=f"target apex b̄* = {diagram['target_apex']:g} m")
    unit = f" [{diagram['unit']}]" if diagram.get("unit") else ""
    label = diagram.get("param_label", diagram["param"])
    axes.set_xlabel(f"{label}: {diagram['param']}{unit}")
    axes.set_ylabel(diagram.get("quantity", "apex height [m]"))
    axes.set_title(f"{diagram['system']} juggler, {diagram['law']} law, "
                   f"{diagram['tracking']} tracking: apex heights against {label}")
    axes.legend(loc="best", fontsize=8, framealpha=0.9, markerscale=6)
    axes.grid(alpha=0.3)
    options.save_figure(figure, path)


def run(args: argparse.Namespace) -> int:
    from juggler_bringup import systems

    system = systems.load(args.system)
    law = options.resolve_law(system, args.law)
    options.bounded_count("steps", args.steps, 2, options.MAX_STEPS)
    options.output_path(args.out)
    if not args.start < args.stop:
        raise ParameterError("from", "must be below --to")
    values = options.resolve_values(system.PARAMS, args)
    with progress.bar(args.steps, f"bifurcation {args.system}", "value", args.json) as bar:
        diagram = analysis.bifurcation(args.system, values, args.param, args.start, args.stop,
                                       args.steps, args.tracking, law, args.seed,
                                       workers=args.workers, scheduler=args.scheduler,
                                       progress=bar.callback)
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
