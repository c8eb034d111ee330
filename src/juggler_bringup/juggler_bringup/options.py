"""Command-line options shared by the sub-commands that take a system's parameters."""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from typing import Any

from juggler_core.params import ParamSpec, load_params_file, parse_assignments, resolve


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
        known = {spec.name for spec in specs}
        from_file = load_params_file(args.config)
        layers.append({k: v for k, v in from_file.items() if k in known})
    layers.append(parse_assignments(args.set))
    return resolve(specs, *layers)
