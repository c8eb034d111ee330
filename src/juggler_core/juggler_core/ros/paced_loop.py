"""A servo loop paced by absolute deadlines, measuring its own jitter and deadline misses.

An rclpy timer cannot hold 1 kHz under load (../shared/ros2-notes.md: 974-984 Hz, p99 period
above 1 ms, down to ~550 Hz when other processes load the machine). This loop computes the
deadline of every period from the start time, ``d_k = t_0 + k / rate`` on CLOCK_MONOTONIC, and
sleeps until it with ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` (through ctypes, which
releases the GIL while sleeping; the thread's timer slack is set to 1 µs). Sleeping to an
absolute deadline never accumulates drift: a late wake-up shortens the next sleep.

Per tick ``k`` it calls ``tick(deadline_ns)``. When a tick starts more than one period late the
loop does not burst to catch up: the periods it slept through are counted as **missed** (not
delivered) and the next tick runs for the newest deadline that has passed. So every period is
either delivered (its tick started inside it) or missed, and

    delivered ratio = ticks run / periods elapsed.

Measured per tick (ring buffers of the last ``window`` ticks): wake latency (start − deadline)
and period jitter (time between consecutive tick starts − nominal period), the tick's own
duration, and the CPU time the loop's thread spent in it (``time.thread_time_ns`` around the
tick: the CPU budget of a servo tick, independent of how loaded the machine is).
:meth:`PacedLoop.stats` summarises them (p50/p99/max, ms; CPU in µs).

**Early ticks.** Given a ``waiter`` (``waiter(timeout_ns) -> bool``: block at most that long,
True when an event arrived, such as a new ball estimate), the loop waits on it until
``wake_guard`` before each deadline, then sleeps exactly to the deadline. When the event comes
first, the tick of the coming deadline runs at once, ahead of it: the period still gets
exactly one tick, for its own deadline, but information that arrived in mid-period leaves
without waiting for the period to end. Early ticks are counted (``early_ticks``) and kept out
of the wake-latency and jitter figures, which describe the ticks that ran on their deadline
(jitter = change of the wake latency between consecutive on-deadline ticks).

Use it in its own thread (:meth:`start` / :meth:`stop`) or as the main loop (:meth:`run`).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

_CLOCK_MONOTONIC = 1
_TIMER_ABSTIME = 1
_PR_SET_TIMERSLACK = 29
_PR_SET_NAME = 15
_EINTR = 4


def set_thread_priority(priority: int) -> bool:
    """SCHED_FIFO at ``priority`` for the calling thread (if > 0); True if it took effect
    (it needs CAP_SYS_NICE or an RLIMIT_RTPRIO allowance)."""
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError:  # PermissionError included
        return False
    return True


def name_thread(name: str) -> bool:
    """Give the calling thread its name in the kernel (``/proc/PID/task/TID/comm``, top -H,
    perf, py-spy), 15 bytes at most; True on success (Linux)."""
    libc = _load_libc()
    if libc is None:
        return False
    try:
        return libc.prctl(_PR_SET_NAME, name.encode()[:15], 0, 0, 0) == 0
    except (AttributeError, ctypes.ArgumentError):
        return False


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _load_libc() -> ctypes.CDLL | None:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.clock_nanosleep.argtypes = [
            ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p,
        ]
        libc.clock_nanosleep.restype = ctypes.c_int
        return libc
    except (OSError, AttributeError):
        return None


class AbsoluteSleeper:
    """Sleep until an absolute CLOCK_MONOTONIC time in ns (``time.monotonic_ns`` clock)."""

    def __init__(self) -> None:
        self._libc = _load_libc()
        self._spec = _Timespec()
        self._spec_ref = ctypes.byref(self._spec)

    @property
    def exact(self) -> bool:
        """True when clock_nanosleep with TIMER_ABSTIME is used (Linux)."""
        return self._libc is not None

    def reduce_timer_slack(self) -> bool:
        """Set the calling thread's timer slack to 1 ns (Linux; default 50 µs)."""
        if self._libc is None:
            return False
        try:
            return self._libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0
        except AttributeError:
            return False

    def sleep_until(self, deadline_ns: int) -> None:
        if self._libc is None:
            remaining = deadline_ns - time.monotonic_ns()
            if remaining > 0:
                time.sleep(remaining * 1e-9)
            return
        self._spec.tv_sec, self._spec.tv_nsec = divmod(deadline_ns, 1_000_000_000)
        while self._libc.clock_nanosleep(
            _CLOCK_MONOTONIC, _TIMER_ABSTIME, self._spec_ref, None
        ) == _EINTR:
            pass


@dataclass(frozen=True)
class LoopStats:
    """Summary of a paced loop since it started (percentiles over the last ``window`` ticks)."""

    rate_hz: float
    ticks: int
    periods: int
    missed: int
    early_ticks: int
    overruns: int
    elapsed_s: float
    achieved_rate_hz: float
    delivered_ratio: float
    wake_latency_p50_ms: float
    wake_latency_p99_ms: float
    wake_latency_max_ms: float
    jitter_p50_ms: float
    jitter_p99_ms: float
    jitter_max_ms: float
    tick_duration_p50_ms: float
    tick_duration_p99_ms: float
    tick_duration_max_ms: float
    tick_cpu_mean_us: float = 0.0
    tick_cpu_p50_us: float = 0.0
    tick_cpu_p99_us: float = 0.0
    realtime: bool = False

    def as_dict(self) -> dict[str, float | int]:
        return dict(self.__dict__)


def _percentiles(values: np.ndarray) -> tuple[float, float, float]:
    if values.size == 0:
        return 0.0, 0.0, 0.0
    p50, p99 = np.percentile(values, (50.0, 99.0))
    return float(p50) * 1e-6, float(p99) * 1e-6, float(values.max()) * 1e-6


class PacedLoop:
    """Call ``tick(deadline_ns)`` once per period at absolute deadlines.

    Args:
        rate_hz: loop rate [Hz].
        tick: the work of one period; gets the period's deadline (CLOCK_MONOTONIC ns). An
            exception stops the loop; it is kept in :attr:`failure` and ``on_failure`` is
            called with it.
        name: thread name.
        window: number of recent ticks kept for percentiles.
        priority: if > 0, try SCHED_FIFO at this priority (needs CAP_SYS_NICE; off by default
            on a shared machine); :attr:`realtime` says whether it was granted.
        waiter: ``waiter(timeout_ns) -> bool`` for early ticks (see the module docstring).
        wake_guard_ns: the waiter is not waited on in the last ``wake_guard_ns`` before a
            deadline (its timeout is less exact than the deadline sleep).
    """

    def __init__(
        self,
        rate_hz: float,
        tick: Callable[[int], None],
        *,
        name: str = "servo",
        window: int = 1 << 16,
        priority: int = 0,
        on_failure: Callable[[BaseException], None] | None = None,
        waiter: Callable[[int], bool] | None = None,
        wake_guard_ns: int = 100_000,
    ) -> None:
        if not rate_hz > 0:
            raise ValueError("rate_hz must be positive")
        self.rate_hz = float(rate_hz)
        self.period_ns = round(1e9 / rate_hz)
        self._tick = tick
        self._name = name
        self._priority = priority
        self._on_failure = on_failure
        self._waiter = waiter
        self._wake_guard_ns = int(wake_guard_ns)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._sleeper = AbsoluteSleeper()
        self._window = window
        self._latency = np.zeros(window, dtype=np.int64)
        self._jitter = np.zeros(window, dtype=np.int64)
        self._duration = np.zeros(window, dtype=np.int64)
        self._cpu = np.zeros(window, dtype=np.int64)
        self.ticks = 0
        self.samples = 0  # on-deadline ticks (the wake-latency and jitter windows)
        self.early_ticks = 0
        self.missed = 0
        self.overruns = 0
        self.start_ns = 0
        self.last_deadline_ns = 0
        self.failure: BaseException | None = None
        self.realtime = False

    # -- running ---------------------------------------------------------------------------
    def start(self) -> None:
        """Run the loop in its own (daemon) thread."""
        if self._thread is not None:
            raise RuntimeError("loop already started")
        self._thread = threading.Thread(target=self.run, name=self._name, daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 1.0) -> None:
        """Ask the loop to stop after the current tick, and wait for its thread."""
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout_s)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def run(self) -> None:
        """The loop itself (blocks until :meth:`stop` or a failing tick)."""
        self._sleeper.reduce_timer_slack()
        name_thread(self._name)
        self._try_realtime()
        period = self.period_ns
        window = self._window
        latency, jitter, duration = self._latency, self._jitter, self._duration
        cpu = self._cpu
        monotonic_ns = time.monotonic_ns
        thread_time_ns = time.thread_time_ns
        tick = self._tick
        stop = self._stop
        waiter, guard = self._waiter, self._wake_guard_ns
        deadline = monotonic_ns() + period
        self.start_ns = deadline
        previous_late = None
        try:
            while not stop.is_set():
                early = False
                if waiter is not None:
                    timeout = deadline - guard - monotonic_ns()
                    early = timeout > 0 and waiter(timeout)
                if not early:
                    self._sleeper.sleep_until(deadline)
                started = monotonic_ns()
                late = started - deadline
                if late >= period:
                    skipped = late // period
                    self.missed += skipped
                    deadline += skipped * period
                    late -= skipped * period
                if early:
                    self.early_ticks += 1
                else:
                    index = self.samples % window
                    latency[index] = late
                    jitter[index] = abs(late - previous_late) if previous_late is not None else 0
                    previous_late = late
                    self.samples += 1
                self.last_deadline_ns = deadline
                cpu_started = thread_time_ns()
                tick(deadline)
                finished = monotonic_ns()
                slot = self.ticks % window
                cpu[slot] = thread_time_ns() - cpu_started
                duration[slot] = finished - started
                self.ticks += 1
                deadline += period
                if finished > deadline:
                    self.overruns += 1
        except BaseException as error:  # the owner decides what a failed tick means
            self.failure = error
            if self._on_failure is not None:
                self._on_failure(error)

    def _try_realtime(self) -> None:
        if self._priority > 0:
            self.realtime = set_thread_priority(self._priority)

    # -- measuring -------------------------------------------------------------------------
    def stats(self) -> LoopStats:
        """Counters since the start and percentiles over the last ``window`` ticks."""
        ticks, missed, overruns = self.ticks, self.missed, self.overruns
        samples = min(self.samples, self._window)
        latency = self._latency[:samples].copy()
        jitter = self._jitter[:samples].copy()
        if self.samples > 1 and samples == self.samples:
            jitter = jitter[1:]  # the first tick has no previous one
        duration = self._duration[:min(ticks, self._window)].copy()
        cpu = self._cpu[:min(ticks, self._window)].copy()
        periods = ticks + missed
        elapsed = periods * self.period_ns * 1e-9
        lat = _percentiles(latency)
        jit = _percentiles(jitter)
        dur = _percentiles(duration)
        return LoopStats(
            rate_hz=self.rate_hz,
            ticks=ticks,
            periods=periods,
            missed=missed,
            early_ticks=self.early_ticks,
            overruns=overruns,
            elapsed_s=elapsed,
            achieved_rate_hz=ticks / elapsed if elapsed > 0 else 0.0,
            delivered_ratio=ticks / periods if periods else 1.0,
            wake_latency_p50_ms=lat[0],
            wake_latency_p99_ms=lat[1],
            wake_latency_max_ms=lat[2],
            jitter_p50_ms=jit[0],
            jitter_p99_ms=jit[1],
            jitter_max_ms=jit[2],
            tick_duration_p50_ms=dur[0],
            tick_duration_p99_ms=dur[1],
            tick_duration_max_ms=dur[2],
            tick_cpu_mean_us=float(cpu.mean()) * 1e-3 if cpu.size else 0.0,
            tick_cpu_p50_us=float(np.percentile(cpu, 50)) * 1e-3 if cpu.size else 0.0,
            tick_cpu_p99_us=float(np.percentile(cpu, 99)) * 1e-3 if cpu.size else 0.0,
            realtime=self.realtime,
        )
