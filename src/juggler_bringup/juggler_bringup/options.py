"""Command-line options and output shared by the sub-commands that take a system's parameters.

Options: ``--law``, ``--tracking``, the parameter options (``--set``, ``--config``, ``--seed``)
and ``--json``. Output: the JSON on stdout, ``name  value`` figure lines, and the one way a
matplotlib figure is set up and written (Agg backend, the output's folder made).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from types import ModuleType
from typing import Any

from juggler_core.errors import ParameterError
from juggler_core.params import (
    ParamSpec,
    check_choice,
    known_values,
    load_params_file,
    parse_assignments,
    resolve,
)

from juggler_bringup import systems

TRACKINGS = ("ideal", "servo")


def add_param_options(parser: argparse.ArgumentParser) -> None:
    """``--set NAME=VALUE`` (repeatable), ``--config FILE`` and ``--seed N``."""
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="set a parameter (vectors as comma-separated lists)")
    parser.add_argument("--config", default=None, metavar="FILE",
                        help="a ROS 2 params file (node: {ros__parameters: ...}) or flat YAML")
    parser.add_argument("--seed", type=int, default=0, help="seed of every random generator")


def resolve_values(specs: Iterable[ParamSpec], args: argparse.Namespace) -> dict[str, Any]:
    """Defaults, then the ``--config`` file's values for known names, then ``--set``."""
    specs = tuple(specs)
    layers: list[dict[str, Any]] = []
    if args.config:
        layers.append(known_values(specs, load_params_file(args.config)))
    layers.append(parse_assignments(args.set))
    return resolve(specs, *layers)


def add_law_option(parser: argparse.ArgumentParser) -> None:
    """``--law L`` (default: the system's first law, see :func:`resolve_law`)."""
    parser.add_argument("--law", default=None, help="mirror law: original | modified")


def add_balls_option(parser: argparse.ArgumentParser) -> None:
    """``--balls N`` (default 1): juggle N balls at once (the two-juggle, N = 2)."""
    parser.add_argument("--balls", type=int, default=1,
                        help="balls juggled at once (2: the two-juggle, docs/two_juggle.md)")


def add_tracking_option(parser: argparse.ArgumentParser, help_text: str | None = None) -> None:
    """``--tracking ideal|servo`` (default ``ideal``)."""
    parser.add_argument("--tracking", choices=TRACKINGS, default="ideal", help=help_text)


def add_run_options(parser: argparse.ArgumentParser,
                    json_help: str = "write the data as JSON to stdout") -> None:
    """The parameter options (:func:`add_param_options`), then ``--json``."""
    add_param_options(parser)
    parser.add_argument("--json", action="store_true", help=json_help)


def load_analysis(system_name: str, analysis: str,
                  what: str | None = None) -> tuple[ModuleType, Callable[..., Any]]:
    """The system module and its ``analysis`` function; a clear error if it has none
    (``'NAME' has no WHAT``, ``what`` defaulting to ``"ANALYSIS analysis"``)."""
    system = systems.load(system_name)
    function = getattr(system, analysis, None)
    if function is None:
        raise ParameterError("system", f"'{system_name}' has no {what or analysis + ' analysis'}")
    return system, function


def resolve_law(system: ModuleType, law: str | None) -> str:
    """``law``, or the system's default (its first) law; an error for one it does not offer."""
    law = law or system.LAWS[0]
    check_choice("law", law, system.LAWS)
    return law


def write_json(data: Any) -> None:
    """``data`` as one line of JSON on stdout."""
    json.dump(data, sys.stdout)
    sys.stdout.write("\n")


def print_figures(figures: Mapping[str, Any], indent: int = 2, width: int = 40) -> None:
    """One ``name value`` line per figure, floats to 6 significant digits."""
    pad = " " * indent
    for name, value in figures.items():
        print(f"{pad}{name:<{width}} {value:.6g}" if isinstance(value, float)
              else f"{pad}{name:<{width}} {value}")


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(figure: Any, path: str | Path) -> None:
    """Lay out ``figure``, write it to ``path`` (making its folder) and close it."""
    import matplotlib.pyplot as plt

    figure.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    plt.close(figure)
