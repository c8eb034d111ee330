"""Command-line options and output shared by the sub-commands that take a system's parameters.

Options: ``--law``, ``--tracking``, the parameter options (``--set``, ``--config``, ``--seed``)
and ``--json``; the argparse types every numeric or text flag uses (:func:`positive_float`,
:func:`positive_int`, :func:`seed`, :func:`nonempty_text`, :func:`bounded_int`: a refusal is
argparse's one-line error, exit 2); the checks of an output file (:func:`output_path`) and of
a size that would allocate (:func:`bounded_count`). Output: the JSON on stdout, ``name  value``
figure lines, and the one way a matplotlib figure is set up and written (Agg backend).
"""

from __future__ import annotations

import argparse
import json
import math
import os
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
    read_params_sections,
    resolve,
)

from juggler_bringup import systems

TRACKINGS = ("ideal", "servo")
#: Largest seed (the nodes' ``seed`` parameter has the same range: 0 .. 2**31 - 1).
SEED_MAX = 2**31 - 1
#: Suggested bounds of the analysis sizes (:func:`bounded_count`): points of a sweep, grid
#: points per axis of a 2-D grid (its cells are the square).
MAX_STEPS = 100_000
MAX_GRID = 1_000


# -- argparse types: each refuses with one clause; argparse makes it one line, exit 2 --------
def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"'{text}' is not a finite number")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0 (a duration, a timeout)."""
    value = _number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{value:g} is not positive")
    return value


def bounded_int(minimum: int, maximum: int) -> Callable[[str], int]:
    """The argparse type of an integer in ``[minimum, maximum]``."""

    def parse(text: str) -> int:
        try:
            value = int(text.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"'{text}' is not an integer") from None
        if not minimum <= value <= maximum:
            raise argparse.ArgumentTypeError(f"{value} is outside {minimum}..{maximum}")
        return value

    parse.__name__ = "integer"  # argparse names the type in its messages
    return parse


def positive_int(text: str) -> int:
    """An integer >= 1 (up to 10**9: a count, never an allocation size)."""
    return bounded_int(1, 10**9)(text)


def seed(text: str) -> int:
    """A seed of the random generators: an integer in 0 .. :data:`SEED_MAX`."""
    return bounded_int(0, SEED_MAX)(text)


def nonempty_text(text: str) -> str:
    """Text that is not empty or blank (``--law ''`` is an error, never the default)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must not be empty")
    return text


def bounded_count(name: str, value: int, minimum: int = 1, maximum: int = MAX_STEPS) -> int:
    """Refuse a size that is not an integer in ``[minimum, maximum]`` before anything is
    allocated (``--steps 100000000000`` would ask numpy for 745 GiB).

    Raises:
        ParameterError: ``name``: outside the range, naming both bounds.
    """
    if isinstance(value, bool) or not isinstance(value, int):
        raise ParameterError(name, f"'{value}' is not an integer")
    if not minimum <= value <= maximum:
        raise ParameterError(name, f"{value} is outside {minimum}..{maximum}")
    return value


def output_path(value: str, suffixes: Iterable[str] | None = (".png",), what: str = "--out",
                overwrite: bool = True) -> Path:
    """Check an output file before any work is done; the path to write.

    ``suffixes``: the accepted endings (compared case-insensitively; None: any). An existing
    regular file is **overwritten** when ``overwrite`` (what matplotlib's ``savefig`` and
    most plotting tools do; a figure is cheap to make again), refused otherwise (a bag is
    not). The folder must exist (it is never made) and be writable: this is tried, by
    opening the file for appending (nothing written) and removing it again if it was new,
    so a read-only mount, ``/proc`` or a missing permission is found even when running as
    root.

    Raises:
        ParameterError: ``what``: an empty name, a folder, an unsupported or missing suffix,
            a missing parent folder, an existing file that may not be overwritten or is not
            a regular file, or a file that cannot be written (one line each).
    """
    text = str(value)
    if not text.strip():
        raise ParameterError(what, "the file name is empty")
    path = Path(text)
    if text.endswith(("/", os.sep)) or path.is_dir():
        raise ParameterError(what, f"{text} is a folder; give a file name in it")
    accepted = None if suffixes is None else tuple(s.lower() for s in suffixes)
    if accepted is not None:
        if path.name.lower() in accepted:
            raise ParameterError(what, f"{text}: the file name before {path.name} is empty")
        if path.suffix.lower() not in accepted:
            found = f"'{path.suffix}' is not supported" if path.suffix else "has no suffix"
            raise ParameterError(what, f"{text} {found} (use {' or '.join(accepted)})")
    parent = path.parent
    if not parent.exists():
        raise ParameterError(what, f"the folder {parent} does not exist")
    if not parent.is_dir():
        raise ParameterError(what, f"{parent} is not a folder")
    existed = path.exists() or path.is_symlink()
    if existed:
        if not overwrite:
            raise ParameterError(what, f"{text} exists (choose another name)")
        if not path.is_file():
            raise ParameterError(what, f"{text} exists and is not a regular file")
    try:
        with path.open("ab"):
            pass
    except OSError as error:
        raise ParameterError(what, f"cannot write {text}: {error.strerror or error}") from None
    if not existed:
        path.unlink(missing_ok=True)
    return path


def output_folder(value: str, what: str = "--out") -> Path:
    """A folder to write into: an existing, writable folder, or a new one (made here) in an
    existing, writable folder. Returns it.

    Raises:
        ParameterError: ``what``: an empty name, a file, a missing parent, or a folder that
            cannot be written (tried with a temporary file, so that it holds for root too).
    """
    import tempfile

    text = str(value)
    if not text.strip():
        raise ParameterError(what, "the folder name is empty")
    folder = Path(text)
    if folder.exists() and not folder.is_dir():
        raise ParameterError(what, f"{text} exists and is not a folder")
    if not folder.exists():
        parent = folder.parent
        if not parent.is_dir():
            raise ParameterError(what, f"the folder {parent} does not exist")
        try:
            folder.mkdir()
        except OSError as error:
            raise ParameterError(what, f"cannot make {text}: {error.strerror or error}") \
                from None
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as error:
        raise ParameterError(what, f"cannot write into {text}: {error.strerror or error}") \
            from None
    return folder


# -- the parameter options --------------------------------------------------------------------
def add_param_options(parser: argparse.ArgumentParser) -> None:
    """``--set NAME=VALUE`` (repeatable), ``--config FILE`` and ``--seed N``."""
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="set a parameter (vectors as comma-separated lists)")
    parser.add_argument("--config", default=None, metavar="FILE", type=nonempty_text,
                        help="a ROS 2 params file (node: {ros__parameters: ...}) or flat YAML; "
                        "a name no node of the system declares is an error")
    parser.add_argument("--seed", type=seed, default=0,
                        help=f"seed of every random generator (0..{SEED_MAX})")


def resolve_values(specs: Iterable[ParamSpec], args: argparse.Namespace) -> dict[str, Any]:
    """Defaults, then the ``--config`` file's values for known names, then ``--set``.

    A name in the ``--config`` file that is neither in ``specs`` nor declared by a node of
    the system's graph (``args.system``) is refused with its name: a ROS params file with
    sections for the graph's other nodes is normal, a misspelt name is not.
    """
    specs = tuple(specs)
    layers: list[dict[str, Any]] = []
    if args.config is not None:
        values = load_params_file(args.config)
        check_config_names(args.config, specs, getattr(args, "system", None))
        layers.append(known_values(specs, values))
    layers.append(parse_assignments(args.set))
    return resolve(specs, *layers)


def check_config_names(path: str | Path, specs: Iterable[ParamSpec],
                       system_name: str | None) -> None:
    """Refuse the names of a ``--config`` file that no node of the system declares and
    ``specs`` (the in-process run's table) does not know (ConfigFileError, every name)."""
    known = {spec.name for spec in specs}
    if all(name in known for section in read_params_sections(path).values()
           for name in section):
        return  # the common case: no node tables (and no rclpy import) needed
    from juggler_bringup import graph_params

    tables = {}
    if system_name is not None:
        system = getattr(systems.load(system_name), "SYSTEM", None)
        tables = graph_params.node_tables(system.name) if system is not None else {}
    graph_params.check_file_names(Path(path), tables, system_name or "juggler", also=known)


def add_law_option(parser: argparse.ArgumentParser) -> None:
    """``--law L`` (default: the system's first law, see :func:`resolve_law`)."""
    parser.add_argument("--law", default=None, type=nonempty_text,
                        help="mirror law: original | modified")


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


def resolve_law(system: ModuleType, law: str | None) -> str:
    """``law``, or the system's default (its first) law when None; an error for one it does
    not offer (an empty name too: never a silent default)."""
    law = system.LAWS[0] if law is None else law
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
