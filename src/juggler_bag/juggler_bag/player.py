"""The player: republishes a bag's serialized messages with the recorded QoS and timing.

Each message is published as the stored CDR bytes (``publish(bytes)`` = ``publish_raw``: the
exact size that was recorded, nothing re-serialized) at ``wall start + (log_time - first
log_time) / rate``, waiting on absolute deadlines (sleep until 0.3 ms before, then spin). Each
topic gets the QoS rosbag2's player would offer (:func:`~.qos.playback_qos`). Topics whose type
is not installed, or whose encoding is not CDR, are named and skipped. ``/clock``
(rosgraph_msgs/Clock, best effort, depth 1) can be published at a fixed wall rate with the bag
time. No executor is needed: publishing does not spin.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from juggler_core.errors import BagError

from .environment import prepare_ros_environment
from .qos import OfferedQos, playback_qos
from .reader import BagReader
from .recorder import import_message_type, to_rclpy_qos
from .select import check_topic_name, compile_pattern, is_hidden

_SPIN_WINDOW = 0.0003  # s: sleep until this close to a deadline, then busy-wait
MAX_CLOCK_HZ = 10_000.0  # /clock rate limit (rosbag2 publishes at tens of Hz)


@dataclass
class PlayOptions:
    """What ``juggler play`` takes (times in seconds, rates in Hz).

    ``topics`` empty plays every topic (service-event topics only when named); ``remap`` maps
    recorded topic names to published ones; ``start_paused`` waits for ``~/resume`` or
    ``~/play_next`` before the first message; ``qos_overrides`` (recorded topic name -> QoS)
    replace the offer chosen from the recorded ones.
    """

    rate: float = 1.0
    loop: bool = False
    topics: tuple[str, ...] = ()
    exclude: str | None = None
    start_offset: float = 0.0
    playback_duration: float | None = None
    delay: float = 0.0
    clock_hz: float | None = None
    remap: dict[str, str] = field(default_factory=dict)
    node_name: str = "juggler_player"
    start_paused: bool = False
    qos_overrides: dict[str, OfferedQos] = field(default_factory=dict)

    def check(self) -> None:
        """Raise BagError for values a user got wrong (non-finite ones included)."""
        def finite(value: float, flag: str, positive: bool) -> None:
            if not math.isfinite(value) or value < 0 or (positive and value == 0):
                raise BagError(f"{flag} must be a finite number {'> 0' if positive else '>= 0'}"
                               f" (got {value})")

        finite(self.rate, "--rate", True)
        finite(self.start_offset, "--start-offset", False)
        if self.playback_duration is not None:
            finite(self.playback_duration, "--playback-duration", True)
        finite(self.delay, "--delay", False)
        if self.clock_hz is not None:
            finite(self.clock_hz, "--clock HZ", True)
            if self.clock_hz > MAX_CLOCK_HZ:
                raise BagError(f"--clock HZ must be at most {MAX_CLOCK_HZ:g} (got "
                               f"{self.clock_hz:g})")
        for source, target in self.remap.items():
            check_topic_name(source, "--remap source", relative=True)
            check_topic_name(target, "--remap target", relative=True)


@dataclass
class PlayResult:
    """What a playback did.

    Attributes:
        published: messages published per recorded topic name.
        skipped: topic -> why it was not played.
        lateness_ns: per message, publish time minus its deadline (ns, >= 0 mostly).
        clock_ticks: /clock messages published.
        loops: complete passes over the bag.
        truncated: the bag had no usable summary (played from a scan).
        problem: why, when truncated.
    """

    published: dict[str, int] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    lateness_ns: list[int] = field(default_factory=list)
    clock_ticks: int = 0
    loops: int = 0
    truncated: bool = False
    problem: str | None = None

    def lateness_percentile(self, q: float) -> float:
        """The ``q`` quantile (0..1) of the lateness, milliseconds (0 when nothing played)."""
        if not self.lateness_ns:
            return 0.0
        ordered = sorted(self.lateness_ns)
        return ordered[min(len(ordered) - 1, int(q * len(ordered)))] / 1e6


def parse_remaps(items: list[str] | tuple[str, ...]) -> dict[str, str]:
    """``["/a:=/b", ...]`` -> ``{"/a": "/b"}``; BagError on a malformed item."""
    remaps = {}
    for item in items:
        source, sep, target = item.partition(":=")
        if not sep or not source or not target:
            raise BagError(f"--remap '{item}' is not FROM:=TO")
        remaps[source] = target
    return remaps


def _wait_until(deadline: float, stop: threading.Event,
                interrupt: threading.Event | None = None) -> bool:
    """Wait for monotonic time ``deadline`` (s); False when ``stop`` was set meanwhile; True
    early when ``interrupt`` is set (the caller checks it)."""
    while True:
        if stop.is_set():  # first: a player that is behind its deadlines still stops
            return False
        if interrupt is not None and interrupt.is_set():
            return True
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return True
        if remaining > _SPIN_WINDOW:
            time.sleep(min(remaining - _SPIN_WINDOW, 0.05))


class Player:
    """Plays one bag through ``node``'s publishers.

    ``Player(node, "run.mcap", PlayOptions(rate=2.0)).play()``; :attr:`result` is filled while
    playing (``play`` returns it). ``log`` receives one line per skipped topic and warnings.
    """

    def __init__(self, node: object, path: str | Path, options: PlayOptions,
                 log: Callable[[str], None] | None = None) -> None:
        options.check()
        self._node = node
        self._options = options
        self._log = log or (lambda line: node.get_logger().info(line))
        self._reader = BagReader(path, on_warning=lambda text: self._log(f"warning: {text}"))
        self.result = PlayResult(truncated=self._reader.truncated, problem=self._reader.problem)
        if self._reader.truncated:
            self._log(f"warning: {path} is truncated ({self._reader.problem}); playing the "
                      "complete chunks")
        exclude = compile_pattern(options.exclude, "--exclude")
        for topic in options.topics:
            if topic not in self._reader.topics:
                self._log(f"warning: {topic} is not in the bag")
        self._publishers: dict[str, object] = {}
        for name, info in sorted(self._reader.topics.items()):
            if options.topics and name not in options.topics:
                continue
            if exclude is not None and exclude.search(name):
                continue
            reason = None
            if not options.topics and is_hidden(name):
                reason = "hidden topic (service events play only when named with --topics)"
            elif info.serialization_format != "cdr":
                reason = f"message encoding '{info.serialization_format}' is not cdr"
            if reason is None:
                try:
                    check_topic_name(name, "recorded topic")
                    msg_class = import_message_type(info.type)
                except BagError as error:
                    reason = str(error) if "topic" in str(error) else \
                        f"type {info.type or '(none)'} is not installed"
            if reason is not None:
                self.result.skipped[name] = reason
                self._log(f"skipping {name}: {reason}")
                continue
            qos = to_rclpy_qos(options.qos_overrides.get(name)
                               or playback_qos(info.offered_qos))
            self._publishers[name] = node.create_publisher(
                msg_class, options.remap.get(name, name), qos)
            self.result.published[name] = 0
        self._paused = threading.Event()
        if options.start_paused:
            self._paused.set()
        self._wake = threading.Event()
        self._steps = 0
        self._services: list[object] = []
        self._clock = None
        if options.clock_hz:
            from juggler_core.ros.qos import CLOCK
            from rosgraph_msgs.msg import Clock

            self._clock = node.create_publisher(Clock, "/clock", CLOCK)
            self._clock_message = Clock()

    def close(self) -> None:
        """Destroy the publishers and close the bag. Idempotent."""
        for publisher in self._publishers.values():
            self._node.destroy_publisher(publisher)
        self._publishers = {}
        for service in self._services:
            self._node.destroy_service(service)
        self._services = []
        if self._clock is not None:
            self._node.destroy_publisher(self._clock)
            self._clock = None
        self._reader.close()

    def _publish_clock(self, bag_time: int) -> None:
        sec, nsec = divmod(bag_time, 1_000_000_000)
        self._clock_message.clock.sec, self._clock_message.clock.nanosec = sec, nsec
        self._clock.publish(self._clock_message)
        self.result.clock_ticks += 1

    def play(self, stop: threading.Event | None = None) -> PlayResult:
        """Play (and loop, if asked) until the end or until ``stop`` is set."""
        stop = stop or threading.Event()
        options, reader = self._options, self._reader
        if reader.start_time is None and (reader.truncated or reader.warnings):
            raise BagError(f"nothing readable in {reader.path}: "
                           f"{reader.problem or reader.warnings[-1]}")
        if reader.start_time is None or not self._publishers:
            self._log("nothing to play")
            return self.result
        begin = reader.start_time + round(options.start_offset * 1e9)
        end = None if options.playback_duration is None else \
            begin + round(options.playback_duration * 1e9)
        if not _wait_until(time.monotonic() + options.delay, stop):
            return self.result
        topics = sorted(self._publishers)
        clock_period = 1.0 / options.clock_hz if options.clock_hz else None
        while not stop.is_set():
            wall0 = next_clock = origin = None
            for message in reader.messages(topics, begin, end):
                if origin is None:  # the first message goes out at once (a damaged start
                    origin = message.log_time  # time in the statistics cannot stall it)
                    wall0 = next_clock = time.monotonic()
                while True:
                    if self._paused.is_set():
                        outcome = self._wait_while_paused(stop)
                        if outcome == "stop":
                            return self.result
                        # Re-anchor: this message goes out now, the rest keep their spacing.
                        wall0 = next_clock = time.monotonic() - \
                            (message.log_time - origin) * 1e-9 / options.rate
                        if outcome == "step":
                            self._publish(message, time.monotonic())
                            break
                    deadline = wall0 + (message.log_time - origin) * 1e-9 / options.rate
                    while clock_period is not None and next_clock <= deadline \
                            and not self._paused.is_set():
                        if not _wait_until(next_clock, stop, self._paused):
                            return self.result
                        if self._paused.is_set():
                            break
                        self._publish_clock(origin + round((next_clock - wall0) * 1e9
                                                           * options.rate))
                        next_clock += clock_period
                    if self._paused.is_set():
                        continue
                    if not _wait_until(deadline, stop, self._paused):
                        return self.result
                    if self._paused.is_set():
                        continue  # paused while waiting: this message waits for resume/step
                    self._publish(message, deadline)
                    break
            self.result.loops += 1
            if not any(self.result.published.values()) and reader.warnings:
                raise BagError(f"nothing readable in {reader.path}: {reader.warnings[-1]}")
            if not options.loop:
                break
        return self.result

    def _publish(self, message: object, deadline: float) -> None:
        self._publishers[message.topic].publish(message.data)
        self.result.lateness_ns.append(round((time.monotonic() - deadline) * 1e9))
        self.result.published[message.topic] += 1

    # -- pause / resume / step (rosbag2's player services) -----------------------------------
    @property
    def paused(self) -> bool:
        """True while playback is paused."""
        return self._paused.is_set()

    def pause(self) -> None:
        """Pause before the next message (idempotent)."""
        self._paused.set()

    def resume(self) -> None:
        """Resume: the next message goes out now, the following ones at their spacing."""
        self._paused.clear()
        self._wake.set()

    def toggle_paused(self) -> bool:
        """Pause or resume; return whether playback is now paused."""
        if self._paused.is_set():
            self.resume()
        else:
            self.pause()
        return self._paused.is_set()

    def play_next(self) -> bool:
        """While paused, publish the next message at once; False when not paused."""
        if not self._paused.is_set():
            return False
        self._steps += 1
        self._wake.set()
        return True

    def _wait_while_paused(self, stop: threading.Event) -> str:
        """Block until stop ("stop"), resume ("resume") or a step request ("step")."""
        while not stop.is_set():
            if self._steps:
                self._steps -= 1
                return "step"
            if not self._paused.is_set():
                return "resume"
            self._wake.wait(0.05)
            self._wake.clear()
        return "stop"

    def create_services(self) -> list[object]:
        """``~/pause``, ``~/resume``, ``~/toggle_paused``, ``~/play_next``, ``~/is_paused``
        (std_srvs/Trigger; rosbag2's player names, its own rosbag2_interfaces types are not
        available). They need an executor spinning the node (:func:`play` runs one)."""
        from std_srvs.srv import Trigger

        def answer(action: Callable[[], tuple[bool, str]]) -> Callable:
            def callback(_request: object, response: object) -> object:
                response.success, response.message = action()
                return response
            return callback

        actions = {
            "pause": lambda: (self.pause() or True, "paused"),
            "resume": lambda: (self.resume() or True, "playing"),
            "toggle_paused": lambda: (True, "paused" if self.toggle_paused() else "playing"),
            "play_next": lambda: (self.play_next(), "stepped" if self.paused
                                  else "not paused: nothing to step"),
            "is_paused": lambda: (self.paused, "paused" if self.paused else "playing"),
        }
        services = [self._node.create_service(Trigger, f"~/{name}", answer(action))
                    for name, action in actions.items()]
        self._services.extend(services)
        return services


def play(path: str | Path, options: PlayOptions, ros_args: list[str] | None = None,
         log: Callable[[str], None] | None = None) -> PlayResult:
    """Run a player process: rclpy up, play, rclpy down; SIGINT/SIGTERM stop it cleanly."""
    options.check()
    BagReader(path).close()  # a missing or corrupt file fails before ROS starts
    notes = prepare_ros_environment()  # before rclpy
    import rclpy
    import rclpy.executors

    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    context = rclpy.Context()
    try:
        rclpy.init(args=ros_args, context=context,
                   signal_handler_options=rclpy.SignalHandlerOptions.NO)
        node = rclpy.create_node(options.node_name, context=context,
                                 start_parameter_services=False)
        for note in notes:
            node.get_logger().info(note)
        player = Player(node, path, options, log)
        player.create_services()
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        spinning = threading.Event()
        spinning.set()

        def serve() -> None:  # the services' callbacks; publishing stays on this thread
            while spinning.is_set() and context.ok():
                executor.spin_once(timeout_sec=0.05)

        server = threading.Thread(target=serve, name="player_services", daemon=True)
        server.start()
        if options.start_paused:
            node.get_logger().info(f"paused: call ~/resume or ~/play_next "
                                   f"({node.get_fully_qualified_name()}/resume)")
        try:
            return player.play(stop)
        finally:
            spinning.clear()
            server.join(5.0)
            executor.shutdown(0.5)
            player.close()
            node.destroy_node()
    finally:
        context.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
