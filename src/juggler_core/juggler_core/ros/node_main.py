"""The shared ``main()`` of every node: init, spin, and a shutdown that always happens.

    def main(args=None) -> int:
        return run_node(SimNode, args)

What it does:

- stale Fast DDS shared-memory files of dead processes are removed first
  (:mod:`juggler_core.ros.shm`: they stall every publisher of a process for ~0.35 s), and the
  process is pointed at the graph's Fast DDS profile
  (:func:`juggler_core.ros.qos.use_large_data_transport`);
- ``rclpy.init`` **without** rclpy's own signal handlers; SIGINT and SIGTERM set a stop flag
  instead (and a second signal ends the process at once);
- builds the node (a :class:`~juggler_core.errors.JugglerError` while building, such as a bad
  parameter in a params file, is logged as one line and the exit code is 2);
- spins the executor in a daemon thread (``spin_once`` with a short timeout in a loop that
  checks the stop flag), while the main thread waits for the flag: a stuck executor can
  never keep the process from reacting to a signal (rclpy 7.1.6's executors were seen to
  ignore SIGINT/SIGTERM, see ../shared/ros2-notes.md);
- the collector sees only what is allocated after start (``gc.freeze``, higher thresholds);
  with ``node.thread_priority`` > 0 every thread of the process runs SCHED_FIFO (see
  :func:`_raise_priority`), and the GIL switch interval is 0.1 ms;
- on stop: a hard deadline is armed first (``faulthandler.dump_traceback_later(..., exit=True)``
  runs in its own C thread, needs no GIL, and ends the process if the clean path hangs), then
  ``node.close()`` if the node has one (stops its servo thread), ``destroy_node()``,
  ``rclpy.try_shutdown()``.

The exit code is 0 after a signal, 1 when the executor thread died with an exception, 2 for
bad input.
"""

from __future__ import annotations

import faulthandler
import gc
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from types import FrameType

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from juggler_core.errors import JugglerError
from juggler_core.ros.qos import use_large_data_transport
from juggler_core.ros.shm import remove_stale_files

SHUTDOWN_DEADLINE_S = 1.5
"""After a stop signal, the process is gone within this time whatever rclpy does."""

SPIN_TIMEOUT_S = 0.05
"""[s] The executor thread's longest wait: how soon it sees the stop flag."""


class _StopFlag:
    """Set by SIGINT/SIGTERM; a second signal restores the default action and re-raises it."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal_name = ""
        self._previous: dict[int, object] = {}

    def install(self) -> None:
        for signum in (signal.SIGINT, signal.SIGTERM):
            self._previous[signum] = signal.signal(signum, self._handle)

    def restore(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        if self.event.is_set():
            signal.signal(signum, signal.SIG_DFL)
            signal.raise_signal(signum)
            return
        self.signal_name = signal.Signals(signum).name
        self.event.set()


def tune_gc() -> None:
    """Move everything built so far out of the collector's sight, and collect young objects
    less often: a full collection of a big heap in the middle of a servo period is a miss."""
    gc.collect()
    gc.freeze()
    gen0, _gen1, _gen2 = gc.get_threshold()
    gc.set_threshold(max(gen0, 50_000), 50, 1000)


def _raise_priority(node: Node) -> None:
    """SCHED_FIFO at ``node.thread_priority`` (if > 0) for every thread of the process (the
    middleware's too, found in /proc/self/task) and so for every thread created after: a
    thread that holds a lock or the GIL the servo thread needs must not be preempted by the
    rest of the machine (priority inversion). The servo thread itself runs one level higher."""
    priority = int(getattr(node, "thread_priority", 0) or 0)
    error = raise_process_priority(priority)
    if error is not None:
        node.get_logger().warning(f"no real-time priority {priority}: {error}")


def raise_process_priority(priority: int) -> str | None:
    """SCHED_FIFO at ``priority`` (if > 0) for every thread of this process now (found in
    /proc/self/task, the middleware's included) and so for every thread they create later.
    Returns None, or why it failed (no CAP_SYS_NICE ...)."""
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return None
    try:
        threads = [int(tid) for tid in os.listdir("/proc/self/task")]
    except OSError:
        threads = [0]
    try:
        for tid in threads:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as error:
        return str(error)
    return None


def _spin(executor: SingleThreadedExecutor, stop: threading.Event, errors: list) -> None:
    try:
        while not stop.is_set() and rclpy.ok(context=executor.context):
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as error:  # reported by the main thread, which then exits 1
        errors.append(error)
    finally:
        stop.set()


def run_node(
    factory: Callable[[], Node],
    args: Sequence[str] | None = None,
    *,
    switch_interval_s: float = 0.0001,
) -> int:
    """Build the node from ``factory``, spin it until SIGINT/SIGTERM, shut down; exit code.

    ``switch_interval_s`` bounds how long a thread waits for the GIL (Python's default 5 ms
    would delay a servo thread's wake-up by up to five periods; measured with the camera
    thread of the sim node: 0.5 ms gives p99 wake-up jitter ≈ 0.6 ms).
    """
    argv = list(sys.argv if args is None else args)
    stale = remove_stale_files()  # before rclpy.init: see juggler_core.ros.shm
    use_large_data_transport()  # before rclpy.init: juggler_core.ros.qos, every node's profile
    stop = _StopFlag()
    stop.install()
    sys.setswitchinterval(switch_interval_s)
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as error:  # bad --ros-args: one line, exit 2
        message = str(error).split(", at ")[0]
        print(f"{argv[0] if argv else 'node'}: error: {message}", file=sys.stderr)
        stop.restore()
        return 2
    node: Node | None = None
    spinner: threading.Thread | None = None
    errors: list[BaseException] = []
    code = 0
    try:
        try:
            node = factory()
        except JugglerError as error:
            rclpy.logging.get_logger("juggler").error(f"{error}")
            return error.exit_code
        if stale:
            node.get_logger().info(f"removed {stale} stale Fast DDS shared-memory files")
        # The full collection before the priority: under SCHED_FIFO its ~0.1 s of CPU, in five
        # nodes starting together, spends the kernel's real-time budget (sched_rt_runtime_us)
        # and the servo loops already running are throttled with everything else.
        tune_gc()
        _raise_priority(node)
        executor = SingleThreadedExecutor(context=node.context)
        executor.add_node(node)
        start = getattr(node, "start", None)
        if callable(start):
            start()
        spinner = threading.Thread(
            target=_spin, args=(executor, stop.event, errors), name="executor", daemon=True
        )
        spinner.start()
        while not stop.event.wait(0.2):
            pass
        if stop.signal_name:
            node.get_logger().info(f"{stop.signal_name}: shutting down")
        if errors:
            node.get_logger().error(f"executor failed: {errors[0]!r}")
            code = 1
        failure = getattr(node, "failure", None)
        if failure:
            node.get_logger().error(f"node failed: {failure}")
            code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        stop.event.set()
        faulthandler.dump_traceback_later(SHUTDOWN_DEADLINE_S, exit=True)
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            if spinner is not None:
                spinner.join(timeout=0.5)
            node.destroy_node()
        rclpy.try_shutdown()
        faulthandler.cancel_dump_traceback_later()
        stop.restore()
    return code


def request_stop() -> None:
    """Stop the node from inside (a node that has finished its work): same path as SIGTERM."""
    signal.raise_signal(signal.SIGTERM)
