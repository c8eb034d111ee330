"""The ``juggler`` command: one entry point, one sub-command per module in ``commands/``.

Every sub-command module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``. What the ROS 2 wheels need in the environment is set for every command
before it runs (:mod:`juggler_bringup.ros_environment`); the notes about it (the DDS
discovery range defaulted to LOCALHOST) are in ``args.ros_notes``, for a command that runs
ROS 2 to show when it starts (so that an error stays one line). User errors are
:class:`~juggler_core.errors.JugglerError`: they are printed as one line on stderr and the
exit code is 2, never a traceback. argparse's own errors (an unknown flag, a bad choice, a
value its type refuses) are one line and exit 2 as well; ``--help`` prints the help and
exits 0.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence
from typing import NoReturn

from juggler_core.errors import JugglerError

from juggler_bringup import commands, ros_environment


class OneLineParser(argparse.ArgumentParser):
    """argparse with one-line errors: ``juggler sim: error: MESSAGE (see juggler sim -h)``,
    exit 2, no usage block (the sub-commands' parsers are of this class too)."""

    def error(self, message: str) -> NoReturn:
        text = " ".join(message.split())
        self.exit(2, f"{self.prog}: error: {text} (see {self.prog} -h)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="juggler",
        description="Robot juggler with the mirror laws of Bühler, Rizzi and Koditschek.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True,
                                       parser_class=OneLineParser)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        sub = subparsers.add_parser(info.name, help=module.HELP, description=module.HELP)
        module.add_arguments(sub)
        sub.set_defaults(handler=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    notes = ros_environment.prepare()  # before any command imports or starts rclpy
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_request:  # --help (0) or an argparse error (2, one line)
        code = exit_request.code
        return code if isinstance(code, int) else (0 if code is None else 2)
    args.ros_notes = notes
    try:
        return int(args.handler(args) or 0)
    except JugglerError as error:
        message = " ".join(str(error).splitlines())  # one line, whatever the value held
        print(f"juggler {args.command}: error: {message}", file=sys.stderr)
        return error.exit_code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
