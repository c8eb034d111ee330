"""``juggler basin SYSTEM``: which starts on a grid of initial conditions the juggle settles from,
and after how many impacts (:mod:`juggler_bringup.analysis.basin`).

The picture: converged starts coloured by the impacts needed to stay within the tolerance of
the fixed point; starts still juggling but not there in their own colour; lost starts grey,
hatched by the kind of loss (legend); the target apex (star) and the fixed point (cross).
The JSON carries the same grids (``settle``, ``status``, ``loss`` with ``loss_kinds``) and
the box searched (``box_search``).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from juggler_core.errors import ParameterError

from juggler_bringup import options
from juggler_bringup.analysis import basin as analysis
from juggler_bringup.analysis import progress

HELP = "basin of attraction of a juggler over a grid of initial conditions (PNG)"
#: Hatching of each kind of loss (analysis.LOSS_KINDS order).
HATCHES = ("////", "xxxx", "....", "\\\\\\\\", "++++", "oo", "--")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("system", help="planar | spatial")
    parser.add_argument("--law", default=None, help="mirror law: original | modified")
    parser.add_argument("--grid", type=int, default=21, help="grid points per axis")
    parser.add_argument("--tracking", choices=("ideal", "servo"), default="ideal",
                        help="ideal: the robot exactly on the law; servo: PD + FF servo")
    options.add_balls_option(parser)
    parser.add_argument("--axes", default=None, metavar="A,B",
                        help="the start's components on x and y: planar offset, height, "
                        "velocity (default from basin_axes); spatial radial, lateral, height, "
                        "radial_velocity, lateral_velocity (default radial,lateral)")
    parser.add_argument("--range", dest="box", default=None, metavar="A0:A1,B0:B1",
                        help="the box of starts, e.g. --range=-0.5:0.5,-0.4:0.4 (write it with "
                        "'=' when it starts with a minus; default: grown until both "
                        "converging and failing starts show)")
    add_sweep_options(parser)
    parser.add_argument("--out", required=True, metavar="FILE.png", help="the basin plot")
    options.add_run_options(parser)


def add_sweep_options(parser: argparse.ArgumentParser) -> None:
    """``--workers N`` and ``--scheduler ADDRESS`` (the work that has no closed form)."""
    parser.add_argument("--workers", type=int, default=1,
                        help="local worker processes for the simulated starts (default 1)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="send the simulated starts to the Dask scheduler at ADDRESS "
                        "(tcp://host:8786)")


def parse_box(text: str | None) -> list[tuple[float, float]] | None:
    """``A0:A1,B0:B1`` as two intervals; a clear error for anything else."""
    if text is None:
        return None
    try:
        box = [tuple(float(v) for v in part.split(":")) for part in text.split(",")]
    except ValueError:
        box = []
    if len(box) != 2 or any(len(b) != 2 or not b[0] < b[1] for b in box):
        raise ParameterError("range", f"'{text}' is not two intervals A0:A1,B0:B1 with A0 < A1")
    return [(b[0], b[1]) for b in box]


def plot(result: dict[str, Any], path: str | Path) -> None:
    """Impacts to settle in colour, not converged apart, losses hatched by kind, target and
    fixed point marked."""
    import numpy as np
    from matplotlib import colors
    from matplotlib.patches import Patch

    plt = options.pyplot()
    x, y = np.array(result["x"], dtype=float), np.array(result["y"], dtype=float)
    status = np.array(result["status"], dtype=int)
    settle = np.array(result["settle"], dtype=float)
    loss = np.array(result["loss"], dtype=int)
    figure, ax = plt.subplots(figsize=(7.4, 6.2), dpi=120)
    handles = []
    lost = status == analysis.LOST
    ax.pcolormesh(x, y, np.where(lost, 1.0, np.nan), shading="nearest", cmap="Greys",
                  vmin=0.0, vmax=4.0)
    juggling = status == analysis.JUGGLING
    if juggling.any():
        ax.pcolormesh(x, y, np.where(juggling, 1.0, np.nan), shading="nearest",
                      cmap=colors.ListedColormap(["#f4a259"]))
        handles.append(Patch(facecolor="#f4a259", label="juggling, not converged"))
    converged = status == analysis.CONVERGED
    if converged.any():
        shown = np.where(converged, settle, np.nan)
        low, top = int(np.nanmin(shown)), int(np.nanmax(shown))
        top = max(top, low + 1)
        norm = colors.BoundaryNorm(np.arange(low - 0.5, top + 1.5), plt.get_cmap("viridis").N)
        mesh = ax.pcolormesh(x, y, shown, shading="nearest", cmap="viridis", norm=norm)
        ticks = np.unique(np.linspace(low, top, min(top - low + 1, 9)).round().astype(int))
        figure.colorbar(mesh, ax=ax, ticks=ticks,
                        label=f"impacts until every apex stays within "
                        f"{1e3 * result['summary']['tolerance_m']:g} mm of the fixed point")
    kinds = result.get("loss_kinds", list(analysis.LOSS_KINDS))
    for index, name in enumerate(kinds):
        mask = lost & (loss == index)
        if not mask.any():
            continue
        hatch = HATCHES[index % len(HATCHES)]
        if len(x) > 1 and len(y) > 1:
            ax.contourf(x, y, mask.astype(float), levels=[0.5, 1.5], colors="none",
                        hatches=[hatch])
        count = int(mask.sum())
        handles.append(Patch(facecolor="#d9d9d9", edgecolor="black", hatch=hatch,
                             label=f"lost: {name} ({count})"))
    ax.plot(*result["fixed_point"], marker="o", markerfacecolor="none", markeredgecolor="black",
            markersize=13, markeredgewidth=1.6, linestyle="none", label="fixed point")
    ax.plot(*result["target"], marker="*", color="red", markersize=11, linestyle="none",
            markeredgecolor="white", label="target apex")
    point_handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=point_handles + handles, fontsize=7, loc="upper center",
              bbox_to_anchor=(0.5, -0.12), ncol=3, frameon=False)
    ax.set_xlabel(result.get("x_name", "x"))
    ax.set_ylabel(result.get("y_name", "y"))
    summary = result["summary"]
    ax.set_title(f"{result['system']} juggler, {result['law']} law, {result['tracking']} "
                 f"tracking: {100 * summary['fraction_converged']:.1f} % converge, "
                 f"{100 * summary['fraction_lost']:.1f} % lost\n"
                 f"{summary['starts']} starts at rest at their apex, "
                 f"{summary['impacts_per_start']} impacts each", fontsize=9)
    options.save_figure(figure, path)


def run(args: argparse.Namespace) -> int:
    from juggler_bringup import systems

    system = systems.load(args.system, args.balls)
    law = options.resolve_law(system, args.law)
    options.bounded_count("grid", args.grid, 2, options.MAX_GRID)
    options.output_path(args.out)
    values = options.resolve_values(system.PARAMS, args)
    if args.balls != 1:
        # the two-juggle's basin over initial phase × apex error (systems/_two_ball_basin.py)
        result = system.basin(values, law, args.grid, args.tracking, args.seed)
    else:
        box = parse_box(args.box)
        axes = None if args.axes is None else [a.strip() for a in args.axes.split(",")]
        with progress.bar(args.grid * args.grid, f"basin {args.system}", "start",
                          args.json) as bar:
            result = analysis.basin(args.system, values, law, args.grid, args.tracking,
                                    args.seed, axes=axes, box=box, workers=args.workers,
                                    scheduler=args.scheduler, progress=bar.callback)
    plot(result, args.out)
    if args.json:
        options.write_json(result)
        return 0
    print(f"{result['system']} juggler, {law} law, {args.tracking} tracking: "
          f"{100 * result['fraction']:.1f} % of {args.grid}×{args.grid} starts converge "
          f"(box {result['box'][0][0]:.3g}..{result['box'][0][1]:.3g} × "
          f"{result['box'][1][0]:.3g}..{result['box'][1][1]:.3g}); wrote {args.out}")
    options.print_figures(result.get("summary", {}))
    for reason, count in result.get("losses", {}).items():
        print(f"  lost: {reason:<38} {count}")
    return 0
