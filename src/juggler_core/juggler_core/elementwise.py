"""Elementwise math for equations written once, run on one state or on a batch.

A law evaluated at every servo tick on one ball state must be fast: a numpy call on a
3-vector costs about a microsecond, a plain float operation a few tens of nanoseconds
(../shared/ros2-notes.md). The same law evaluated on thousands of states (the in-process
runners, the analyses) wants numpy. Code that uses only arithmetic operators and the functions
of a :class:`Maths` serves both: :data:`SCALAR` takes Python floats (``math``), :data:`ARRAY`
numpy arrays (elementwise, broadcasting). Python's ``%`` has numpy's ``mod`` semantics on both.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np


class Maths(NamedTuple):
    """The elementwise functions the laws need."""

    atan2: Callable[[Any, Any], Any]
    hypot: Callable[[Any, Any], Any]
    atan: Callable[[Any], Any]
    sqrt: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    sin: Callable[[Any], Any]


SCALAR = Maths(math.atan2, math.hypot, math.atan, math.sqrt, math.cos, math.sin)
ARRAY = Maths(np.arctan2, np.hypot, np.arctan, np.sqrt, np.cos, np.sin)


def split(vector: Any, size: int) -> tuple[Maths, tuple[Any, ...]]:
    """The components of one vector ``(size,)`` as floats with :data:`SCALAR`, or of a batch
    ``(..., size)`` as arrays with :data:`ARRAY`."""
    array = np.asarray(vector, dtype=float)
    if array.ndim == 1:
        return SCALAR, tuple(array.tolist())
    return ARRAY, tuple(array[..., i] for i in range(size))


def joined(maths: Maths, values: tuple[Any, ...]) -> np.ndarray:
    """Components back into one array ``(n,)`` (scalar) or ``(..., n)`` (batch)."""
    if maths is SCALAR:
        return np.array(values)
    return np.stack(np.broadcast_arrays(*values), axis=-1)
