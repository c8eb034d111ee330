"""Progress bars for long work: the one rule every command follows.

A bar is drawn (tqdm, on stderr) only when stderr is a terminal and the command was not asked
for ``--json``; otherwise the work is silent. Library code never draws: it takes a
``progress(amount)`` callback (amount done since the last call, in the bar's unit) and the
command passes :meth:`Progress.update` or nothing.
"""

from __future__ import annotations

import sys
from types import TracebackType
from typing import Any, TextIO


def wanted(json_output: bool, stream: TextIO | None = None) -> bool:
    """Whether to draw a bar: ``stream`` (default stderr) is a terminal and no ``--json``."""
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    return (not json_output) and bool(isatty and isatty())


class Progress:
    """A progress bar that may be disabled; use as a context manager.

    Args:
        total: the amount of work (``None``: unknown).
        description: a few words shown before the bar.
        unit: what one unit of work is (``start``, ``impact``, ``value`` ...).
        enabled: draw the bar (see :func:`wanted`); disabled, every call does nothing.
    """

    def __init__(self, total: float | None, description: str, unit: str,
                 enabled: bool) -> None:
        self._bar: Any = None
        if enabled:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=description, unit=unit, file=sys.stderr,
                             dynamic_ncols=True, leave=False, smoothing=0.1)

    def update(self, amount: float = 1) -> None:
        """Count ``amount`` more units done."""
        if self._bar is not None:
            self._bar.update(amount)

    def close(self) -> None:
        """Remove the bar."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    @property
    def callback(self) -> Any:
        """:meth:`update` when drawing, else ``None`` (so the work skips its bookkeeping)."""
        return self.update if self._bar is not None else None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()


def bar(total: float | None, description: str, unit: str, json_output: bool) -> Progress:
    """The command-line bar: drawn only when :func:`wanted`."""
    return Progress(total, description, unit, wanted(json_output))
