"""``juggler stability SYSTEM``: the fixed point, its Jacobian, and where the gains make it stable.

Calls :func:`juggler_bringup.analysis.stability.stability`. The dict this command draws:

- ``panels``: a list of slices, each ``{"title", "x_name", "y_name", "x": [nx], "y": [ny],
  "spectral_radius": [[nx] * ny] (-1 where there is no fixed point), "point": [x, y] (the
  configured gains), "boundaries": [{"label", "x": [...], "y": [...]}] (analytic lines)}``;
- ``summary``: flat ``name: number`` figures, printed one a line;
- anything else (``jacobian``, ``eigenvalues``, ``proof_outline`` ...) is kept in the JSON and the
  flat numeric entries of ``proof_outline`` are printed too.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from juggler_bringup import options
from juggler_bringup.analysis import progress
from juggler_bringup.analysis import stability as analysis

HELP = "stability of a juggler's fixed point over its gains, from its return map (PNG)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("system", help="planar | spatial")
    options.add_law_option(parser)
    parser.add_argument("--grid", type=int, default=41, help="grid points per gain axis")
    options.add_balls_option(parser)
    parser.add_argument("--out", required=True, metavar="FILE.png", help="the region plot")
    options.add_run_options(parser)


def plot(result: dict[str, Any], path: str | Path) -> None:
    """Draw every panel: spectral radius as colour, the |λ| = 1 contour, boundaries, the gains."""
    import numpy as np

    plt = options.pyplot()

    panels = result["panels"]
    figure, axes = plt.subplots(1, len(panels), figsize=(5.4 * len(panels), 5.4), dpi=110,
                                squeeze=False)
    for ax, panel in zip(axes[0], panels, strict=True):
        x, y = np.array(panel["x"]), np.array(panel["y"])
        radius = np.array(panel["spectral_radius"], dtype=float)
        radius = np.where(radius < 0, np.nan, radius)
        mesh = ax.pcolormesh(x, y, np.minimum(radius, 2.0), shading="auto", cmap="RdYlBu_r",
                             vmin=0.0, vmax=2.0)
        if np.nanmin(radius) < 1.0 < np.nanmax(radius):
            ax.contour(x, y, radius, levels=[1.0], colors="black", linewidths=1.6)
        for line in panel.get("boundaries", []):
            ax.plot(line["x"], line["y"], "--", linewidth=1.4,
                    label=f"analytic: {line['label']}")
        ax.plot(*panel["point"], marker="*", color="gold", markeredgecolor="black",
                markersize=13, linestyle="none", label="configured gains")
        ax.set_xlim(x[0], x[-1])
        ax.set_ylim(y[0], y[-1])
        ax.set_xlabel(panel["x_name"])
        ax.set_ylabel(panel["y_name"])
        ax.set_title(panel["title"], fontsize=9)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2,
                  frameon=False)
        figure.colorbar(mesh, ax=ax, label="spectral radius of DΦ at the fixed point "
                        "(black: = 1)")
    figure.suptitle(f"{result['system']} juggler, {result['law']} law: stable where the "
                    "spectral radius < 1")
    options.save_figure(figure, path)


def run(args: argparse.Namespace) -> int:
    from juggler_bringup import systems

    system = systems.load(args.system, args.balls)
    law = options.resolve_law(system, args.law)
    options.bounded_count("grid", args.grid, 3, 400)
    options.output_path(args.out)
    values = options.resolve_values(system.PARAMS, args)
    if args.balls != 1:
        # the two-juggle's coupled map over (κ1, κ_φ) (systems/_two_ball.py)
        result = system.stability(values, law, args.grid, args.seed)
    else:
        total = analysis.PANELS.get(args.system)
        with progress.bar(total, f"stability {args.system}", "slice", args.json) as bar:
            result = analysis.stability(args.system, values, law, args.grid, args.seed,
                                        progress=bar.callback)
    plot(result, args.out)
    if args.json:
        options.write_json(result)
        return 0
    print(f"{result['system']} juggler, {law} law: fixed point "
          f"{'stable' if result.get('stable') else 'unstable'}; wrote {args.out}")
    options.print_figures(result.get("summary", {}))
    outline = result.get("proof_outline") or {}
    if outline:
        print("  proof outline (measured):")
        numbers = {name: value for name, value in outline.items()
                   if isinstance(value, float | int | bool)}
        options.print_figures(numbers, indent=4, width=44)
    return 0
