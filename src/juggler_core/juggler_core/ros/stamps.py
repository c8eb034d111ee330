"""Times at the interfaces: CLOCK_MONOTONIC deadlines, ROS time and builtin_interfaces/Time.

A paced loop runs on CLOCK_MONOTONIC (it never jumps); message stamps are ROS time, which is
the system clock (CLOCK_REALTIME) unless ``use_sim_time`` is on. :class:`StampClock` converts a
monotonic deadline to ROS time with an offset sampled at start (re-sampled on demand), so a
tick's stamp is its nominal deadline, free of the wake-up jitter. With ``use_sim_time`` the
node's clock (driven by /clock) is read instead.
"""

from __future__ import annotations

import time

from builtin_interfaces.msg import Time
from rclpy.clock import Clock


def to_msg(nanoseconds: int, msg: Time | None = None) -> Time:
    """Integer nanoseconds → builtin_interfaces/Time (filled in place when ``msg`` is given)."""
    msg = Time() if msg is None else msg
    msg.sec, msg.nanosec = divmod(int(nanoseconds), 1_000_000_000)
    return msg


def from_msg(stamp: Time) -> int:
    """builtin_interfaces/Time → integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def realtime_minus_monotonic_ns() -> int:
    """Offset from CLOCK_MONOTONIC to CLOCK_REALTIME, sampled tightly (best of 5)."""
    best = None
    for _ in range(5):
        before = time.monotonic_ns()
        real = time.time_ns()
        after = time.monotonic_ns()
        spread = after - before
        if best is None or spread < best[0]:
            best = (spread, real - (before + after) // 2)
    return best[1]


class StampClock:
    """Monotonic ns → ROS time ns for stamping; follows the node's clock under sim time."""

    #: How often the clock is asked whether sim time is active [ns] (the question is a call
    #: into rcl under a lock; the answer changes only when use_sim_time is set).
    SIM_TIME_CHECK_NS = 100_000_000

    def __init__(self, clock: Clock) -> None:
        self._clock = clock
        self.offset_ns = realtime_minus_monotonic_ns()
        self._sim_time = False
        self._checked_ns = -self.SIM_TIME_CHECK_NS

    @property
    def sim_time(self) -> bool:
        now = time.monotonic_ns()
        if now - self._checked_ns >= self.SIM_TIME_CHECK_NS:
            self._sim_time = bool(getattr(self._clock, "ros_time_is_active", False))
            self._checked_ns = now
        return self._sim_time

    def resync(self) -> None:
        """Re-sample the offset (after the system clock was stepped)."""
        self.offset_ns = realtime_minus_monotonic_ns()

    def ros_ns(self, monotonic_ns: int) -> int:
        """ROS time of a CLOCK_MONOTONIC instant (the node's clock now, under sim time)."""
        if self.sim_time:
            return self._clock.now().nanoseconds
        return monotonic_ns + self.offset_ns

    def monotonic_ns(self, ros_ns: int) -> int:
        """CLOCK_MONOTONIC instant of a ROS time stamp (wall-clock time only)."""
        return ros_ns - self.offset_ns
