"""The jugglers that run in-process: each module here wires one system's parts.

A system module defines:

- ``NAME``: the system's name on the command line (``line``, ``planar``, ``spatial``);
- ``LAWS``: the mirror laws it offers, the default first;
- ``PARAMS``: its :class:`~juggler_core.params.ParamSpec` table;
- ``simulate(values, tracking, law, impacts, duration, seed) -> RunResult``;
- optionally ``BALLS``: ``{count: runner}``, the system juggling that many balls (an object
  with the same attributes, ``juggler sim NAME --balls 2``).

The analyses (``basin``, ``bifurcation``, ``stability``, ``experiment``) live in
:mod:`juggler_bringup.analysis` and call a system's ``run``/``simulate``; a system module
imports from there only the parameters the analyses add (:mod:`juggler_bringup.analysis.params`).
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec, ParamValue, check_choice


def names() -> list[str]:
    """Names of the systems that are installed."""
    return sorted(
        info.name for info in pkgutil.iter_modules(__path__) if not info.name.startswith("_")
    )


def load(name: str, balls: int = 1) -> Any:
    """The system module called ``name``; a clear error for an unknown one. With ``balls`` > 1
    the module's runner for that many balls (``BALLS[balls]``, the same attributes: the
    two-juggle's :class:`~juggler_bringup.systems._two_ball.TwoBallRunner`)."""
    check_choice("system", name, names())
    module = importlib.import_module(f"{__name__}.{name}")
    if balls == 1:
        return module
    runner = getattr(module, "BALLS", {}).get(balls)
    if runner is None:
        offered = ", ".join(str(n) for n in (1, *getattr(module, "BALLS", {})))
        raise ParameterError("balls", f"{balls} is not offered by {name} (it juggles {offered})")
    return runner


def sweep_grid(specs: Iterable[ParamSpec], system: str, param: str, start: float, stop: float,
               steps: int, check: Callable[[str, ParamValue], object],
               ) -> tuple[np.ndarray, ParamSpec]:
    """The values a bifurcation diagram sweeps (shape ``(steps,)``) and the parameter's spec.

    Both ends are validated by the parameter's spec and by ``check(param, value)`` (which
    builds the system's configuration), so a sweep that would leave the physical range fails
    before any simulation runs, naming the parameter.
    """
    spec = {s.name: s for s in specs}.get(param)
    if spec is None or spec.kind != "float":
        raise ParameterError("param", f"'{param}' is not a numeric parameter of {system}")
    if steps < 2:
        raise ParameterError("steps", "must be at least 2")
    grid = np.linspace(start, stop, steps)
    for value in (grid[0], grid[-1]):
        check(param, spec.validate(float(value)))
    return grid, spec
