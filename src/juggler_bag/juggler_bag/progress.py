"""Progress bars for long bag work (a scan of a truncated file, plotting a large bag).

A bar is drawn with tqdm on stderr only when it is asked for *and* stderr is a terminal, so
``--json`` output, pipes, logs and tests stay quiet.
"""

from __future__ import annotations

import sys

from tqdm import tqdm


def progress_bar(total: int, description: str, enabled: bool, unit: str = "B") -> tqdm:
    """A tqdm bar over ``total`` units (bytes by default), disabled unless ``enabled`` and
    stderr is a terminal. Use as a context manager; ``update(n)`` advances it."""
    shown = bool(enabled) and sys.stderr is not None and sys.stderr.isatty()
    return tqdm(total=total, desc=description, unit=unit, unit_scale=unit == "B",
                disable=not shown, file=sys.stderr, leave=False, dynamic_ncols=True)
