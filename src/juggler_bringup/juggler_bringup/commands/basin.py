"""``juggler basin SYSTEM``: which starts on a grid of initial conditions the juggle converges from.

Calls ``system.basin(values, law, grid, tracking, seed) -> dict``. The dict this command draws:

- ``x_name``, ``y_name``: axis labels; ``x`` [nx], ``y`` [ny]: the grid's coordinates;
- ``converged``: [[bool] * nx] * ny, whether the start at (x[j], y[i]) converged;
- ``final_error`` (optional): [[float] * nx] * ny, distance of the last apex from the target
  [m], -1 where the ball was lost;
- ``fraction``: the fraction of starts that converged; ``point`` (optional): [x, y] of the
  target, marked on the plot; ``summary`` (optional): flat ``name: number`` figures, printed;
- anything else (``losses``, ``params`` ...) is kept in the JSON.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from juggler_core.errors import ParameterError

from juggler_bringup import options

HELP = "basin of attraction of a juggler over a grid of initial conditions (PNG)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("system", help="planar | spatial")
    parser.add_argument("--law", default=None, help="mirror law: original | modified")
    parser.add_argument("--grid", type=int, default=21, help="grid points per axis")
    parser.add_argument("--tracking", choices=("ideal", "servo"), default="ideal",
                        help="ideal: the robot exactly on the law; servo: PD + FF servo")
    options.add_balls_option(parser)
    parser.add_argument("--out", required=True, metavar="FILE.png", help="the basin plot")
    options.add_run_options(parser)


def plot(result: dict[str, Any], path: str | Path) -> None:
    """Converged starts in colour by their final error, lost ones grey, the target starred."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    x, y = np.array(result["x"], dtype=float), np.array(result["y"], dtype=float)
    converged = np.array(result["converged"], dtype=bool)
    figure, ax = plt.subplots(figsize=(6.0, 5.0), dpi=110)
    ax.pcolormesh(x, y, np.where(converged, np.nan, 0.0), shading="auto", cmap="Greys",
                  vmin=-1.0, vmax=1.0)
    if "final_error" in result:
        error = np.array(result["final_error"], dtype=float)
        shown = np.where(converged & (error > 0.0), error, np.nan)
        if np.any(np.isfinite(shown)):
            mesh = ax.pcolormesh(x, y, np.log10(shown), shading="auto", cmap="viridis")
            figure.colorbar(mesh, ax=ax, label="log10 final apex error [m] (grey: not converged)")
        else:
            ax.pcolormesh(x, y, np.where(converged, 1.0, np.nan), shading="auto",
                          cmap="summer", vmin=0.0, vmax=2.0)
    else:
        ax.pcolormesh(x, y, np.where(converged, 1.0, np.nan), shading="auto", cmap="summer",
                      vmin=0.0, vmax=2.0)
    if "point" in result:
        ax.plot(*result["point"], "r*", markersize=12, label="target")
        ax.legend(fontsize=8, loc="upper right")
    ax.set_xlabel(result.get("x_name", "x"))
    ax.set_ylabel(result.get("y_name", "y"))
    ax.set_title(f"{result.get('system', '')} juggler, {result.get('law', '')} law, "
                 f"{result.get('tracking', '')} tracking: {100 * result['fraction']:.1f} % "
                 "converge", fontsize=10)
    options.save_figure(figure, path)


def run(args: argparse.Namespace) -> int:
    system, analysis = options.load_analysis(args.system, "basin", balls=args.balls)
    law = options.resolve_law(system, args.law)
    if not 2 <= args.grid <= 400:
        raise ParameterError("grid", "must be between 2 and 400")
    values = options.resolve_values(system.PARAMS, args)
    result = analysis(values, law, args.grid, args.tracking, args.seed)
    plot(result, args.out)
    if args.json:
        options.write_json(result)
        return 0
    print(f"{result.get('system', args.system)} juggler, {law} law, {args.tracking} tracking: "
          f"{100 * result['fraction']:.1f} % of {args.grid}×{args.grid} starts converge; "
          f"wrote {args.out}")
    options.print_figures(result.get("summary", {}))
    return 0
