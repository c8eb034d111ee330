"""What an in-process run produces: one record per impact, and the run's outcome.

These are the JSON objects of ``juggler sim ... --json`` (see the README): positions are
always written as [x, y, z] in the system's frame (the line juggler's x and y are 0; the
planar juggler's y is 0, x along the incline's horizontal and z up the incline).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike


def as_xyz(vector: ArrayLike) -> list[float]:
    """A 1-, 2- or 3-vector (vertical last) as [x, y, z]."""
    values = [float(v) for v in np.atleast_1d(np.asarray(vector, dtype=float))]
    if len(values) == 1:
        return [0.0, 0.0, values[0]]
    if len(values) == 2:
        return [values[0], 0.0, values[1]]
    return values


@dataclass(frozen=True)
class Impact:
    """One impact: when, where, how the ball left, and the apex of the flight that follows;
    ``ball_index`` says which ball (0 in one-ball runs, whose JSON leaves it out)."""

    time: float
    ball_position: tuple[float, ...]
    velocity_out: tuple[float, ...]
    apex: tuple[float, ...]
    ball_index: int = 0

    def to_json(self, with_ball_index: bool = False) -> dict[str, Any]:
        record: dict[str, Any] = {"t": self.time}
        if with_ball_index:
            record["ball_index"] = self.ball_index
        return record | {
            "ball": as_xyz(self.ball_position),
            "velocity_out": as_xyz(self.velocity_out),
            "apex": as_xyz(self.apex),
        }


@dataclass
class RunResult:
    """Outcome of a run: the impacts in order, and whether (and why) the ball was lost."""

    system: str
    params: dict[str, Any]
    impacts: list[Impact] = field(default_factory=list)
    dropped: bool = False
    reason: str = ""
    duration: float = 0.0

    def apex_heights(self) -> np.ndarray:
        """Vertical coordinate of every apex, shape ``(n,)`` [m]."""
        return np.array([impact.apex[-1] for impact in self.impacts])

    def to_json(self) -> dict[str, Any]:
        return {
            "system": self.system,
            "params": {k: list(v) if isinstance(v, tuple) else v for k, v in self.params.items()},
            "impacts": [impact.to_json() for impact in self.impacts],
            "dropped": self.dropped,
            "reason": self.reason,
            "duration": self.duration,
        }
