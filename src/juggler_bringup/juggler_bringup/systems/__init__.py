"""The jugglers that run in-process: each module here wires one system's parts.

A system module defines:

- ``NAME``: the system's name on the command line (``line``, ``planar``, ``spatial``);
- ``LAWS``: the mirror laws it offers, the default first;
- ``PARAMS``: its :class:`~juggler_core.params.ParamSpec` table;
- ``simulate(values, tracking, law, impacts, duration, seed) -> RunResult``.

Analysis sub-commands (``bifurcation``, ``stability``, ``basin``, ``experiment``) look for
functions of the same name in the system module.
"""

from __future__ import annotations

import importlib
import pkgutil
from types import ModuleType

from juggler_core.params import check_choice


def names() -> list[str]:
    """Names of the systems that are installed."""
    return sorted(
        info.name for info in pkgutil.iter_modules(__path__) if not info.name.startswith("_")
    )


def load(name: str) -> ModuleType:
    """The system module called ``name``; a clear error for an unknown one."""
    check_choice("system", name, names())
    return importlib.import_module(f"{__name__}.{name}")
