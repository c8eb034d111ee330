"""``juggler experiment SYSTEM``: the paper's section 4.3, original vs modified mirror law.

Calls :func:`juggler_bringup.analysis.experiment.experiment` (``--seeds N``: a Monte-Carlo run
over N seeds, ``--workers``/``--scheduler`` to run them in parallel) -> dict with
``laws: {law: {figure: value}}``, ``series: {law: {"apex_x": [...], "apex_z": [...]}}``,
``kicks: {impact: [dvx, dvz]}`` and ``target: [x, z]``; writes ``DIR/experiment.json`` and
``DIR/experiment.png`` and prints the table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from juggler_bringup import options
from juggler_bringup.analysis import experiment as analysis
from juggler_bringup.analysis import progress
from juggler_bringup.commands.basin import add_sweep_options

HELP = "compare the original and the modified mirror law under the same noise and kicks"

ROWS = (
    ("height_error_rms_m", "apex height error, RMS [mm]", 1e3),
    ("height_error_steady_rms_m", "apex height error, steady RMS [mm]", 1e3),
    ("height_error_max_m", "apex height error, max [mm]", 1e3),
    ("horizontal_error_rms_m", "horizontal error, RMS [mm]", 1e3),
    ("horizontal_error_steady_rms_m", "horizontal error, steady RMS [mm]", 1e3),
    ("horizontal_error_max_m", "horizontal error, max [mm]", 1e3),
    ("recovery_impacts_mean", "impacts to recover, mean", 1.0),
    ("recovery_impacts_max", "impacts to recover, max", 1.0),
    ("spectral_radius_linear", "spectral radius of DΦ at the fixed point", 1.0),
    ("impacts", "impacts", 1.0),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("system", help="planar | spatial")
    parser.add_argument("--out", required=True, metavar="DIR", help="where to write the results")
    parser.add_argument("--impacts", type=int, default=200, help="impacts per law")
    parser.add_argument("--seeds", type=int, default=1,
                        help="Monte-Carlo: run the seeds --seed .. --seed + N - 1 and report "
                        "the spread of every figure")
    add_sweep_options(parser)
    options.add_run_options(parser)


def table(result: dict[str, Any]) -> str:
    laws = list(result["laws"])
    lines = [f"{'':<44}" + "".join(f"{law:>14}" for law in laws)]
    for key, label, scale in ROWS:
        cells = []
        for law in laws:
            value = result["laws"][law].get(key)
            cells.append(f"{'-':>14}" if value is None else f"{value * scale:>14.4g}")
        lines.append(f"{label:<44}" + "".join(cells))
    lost = [f"{law}: {r['reason']}" for law, r in result["laws"].items() if r["dropped"]]
    lines.append("ball lost: " + ("; ".join(lost) if lost else "no"))
    return "\n".join(lines)


def plot(result: dict[str, Any], path: Path) -> None:
    plt = options.pyplot()
    figure, axes = plt.subplots(2, 1, figsize=(10, 6.5), dpi=110, sharex=True)
    target = result["target"]
    for law, data in result["series"].items():
        axes[0].plot([z - target[1] for z in data["apex_z"]], ".-", markersize=3,
                     linewidth=0.8, label=law)
        axes[1].plot([x - target[0] for x in data["apex_x"]], ".-", markersize=3,
                     linewidth=0.8, label=law)
    for impact in result["kicks"]:
        for ax in axes:
            ax.axvline(int(impact), color="grey", linewidth=0.6, linestyle=":")
    axes[0].set_ylabel("apex height error [m]")
    axes[1].set_ylabel("apex horizontal error [m]")
    axes[1].set_xlabel("impact (dotted: kicks)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    figure.suptitle(f"{result['system']} juggler: original vs modified mirror law "
                    f"({result['tracking']} tracking, same noise and kicks)")
    options.save_figure(figure, path)


def run(args: argparse.Namespace) -> int:
    from juggler_bringup import systems

    system = systems.load(args.system)
    options.bounded_count("impacts", args.impacts, 1, options.MAX_STEPS)
    out = options.output_folder(args.out)
    values = options.resolve_values(system.PARAMS, args)
    with progress.bar(args.seeds, f"experiment {args.system}", "seed", args.json) as bar:
        result = analysis.experiment(args.system, values, args.impacts, args.seed, args.seeds,
                                     args.workers, args.scheduler, progress=bar.callback)
    (out / "experiment.json").write_text(json.dumps(result, indent=1) + "\n")
    plot(result, out / "experiment.png")
    if args.json:
        options.write_json(result)
        return 0
    print(table(result))
    if "monte_carlo" in result:
        print(spread_table(result))
    print(f"wrote {out / 'experiment.json'} and {out / 'experiment.png'}")
    return 0


def spread_table(result: dict[str, Any]) -> str:
    """Mean ± std over the seeds of every row of :data:`ROWS`."""
    laws = list(result["monte_carlo"])
    seeds = result["seeds"]
    lines = [f"over {len(seeds)} seeds ({seeds[0]}..{seeds[-1]}), mean ± std:",
             f"{'':<44}" + "".join(f"{law:>22}" for law in laws)]
    for key, label, scale in ROWS:
        cells = []
        for law in laws:
            figure = result["monte_carlo"][law].get(key)
            cells.append(f"{'-':>22}" if figure is None else
                         f"{figure['mean'] * scale:>12.4g} ± {figure['std'] * scale:<7.2g}")
        lines.append(f"{label:<44}" + "".join(cells))
    lost = ", ".join(f"{law} {100 * result['monte_carlo'][law]['dropped']['mean']:.0f} %"
                     for law in laws)
    lines.append(f"ball lost in: {lost} of the seeds")
    return "\n".join(lines)
