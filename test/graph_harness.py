"""Helpers of the node-graph tests (test/test_graph_*.py): processes and a probe node.

- :func:`domain` gives each test its own ROS_DOMAIN_ID, derived from the session's one;
- :class:`Processes` starts node processes (logs to files, never to a pipe that could fill)
  and ends every one of them in teardown: SIGINT, wait, SIGKILL;
- :class:`Probe` is the test's own rclpy node in its own context on that domain, spinning in
  a thread: it records the topics it is told to, publishes, and calls parameter services;
- :func:`record_spatial_run` records the whole spatial graph once (the session fixture
  ``recorded_spatial_run`` of conftest.py, which both replay tests read).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter

REPO_ROOT = Path(__file__).resolve().parent.parent
CONFIG = REPO_ROOT / "config"
DOMAIN_OFFSET = 37  # keeps these tests' domains away from the other areas' base + small k


def domain(index: int) -> int:
    """ROS_DOMAIN_ID of test ``index``: the session's domain + an offset, within 1..100.

    Never 0, the default domain that any unconfigured ROS 2 process on the machine joins.
    """
    base = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    return 1 + (base + DOMAIN_OFFSET + index) % 100


def ros_env(domain_id: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return env


def node_command(module: str, *ros_args: str, params: Sequence[Path] = ()) -> list[str]:
    command = [sys.executable, "-m", module, "--ros-args"]
    for path in params:
        command += ["--params-file", str(path)]
    return command + list(ros_args)


class Processes:
    """Child processes of one test; :meth:`close` ends them all (SIGINT, wait, SIGKILL)."""

    def __init__(self, domain_id: int, log_dir: Path) -> None:
        self.env = ros_env(domain_id)
        self.log_dir = log_dir
        self.children: dict[str, subprocess.Popen] = {}
        self._logs: list[Any] = []

    def start(self, name: str, command: Sequence[str]) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}.log", "w")  # noqa: SIM115 (closed in close())
        self._logs.append(log)
        process = subprocess.Popen(list(command), env=self.env, stdout=log,
                                   stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                   cwd=REPO_ROOT, start_new_session=True)
        self.children[name] = process
        return process

    def log(self, name: str) -> str:
        path = self.log_dir / f"{name}.log"
        return path.read_text() if path.exists() else ""

    def stop(self, name: str, sig: int = signal.SIGINT, timeout: float = 5.0) -> float:
        """Send ``sig`` and wait; the seconds it took to exit (killed after ``timeout``)."""
        process = self.children[name]
        started = time.monotonic()
        if process.poll() is None:
            process.send_signal(sig)
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            _reap(process)
            return float("inf")
        return time.monotonic() - started

    def close(self) -> None:
        """SIGINT to every child, SIGKILL to those left after 3 s, then wait for all of them:
        one child slow to go (a killed process needs the CPU to exit, and on one busy core it
        waits behind the real-time threads) never leaves the others running."""
        for process in self.children.values():
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 3.0
        for process in self.children.values():
            try:
                process.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                process.kill()
        for process in self.children.values():
            _reap(process)
        for log in self._logs:
            log.close()


def _reap(process: subprocess.Popen, timeout_s: float = 60.0) -> None:
    """Wait for a killed ``process`` to be gone (SIGKILL again each second meanwhile)."""
    deadline = time.monotonic() + timeout_s
    while process.poll() is None and time.monotonic() < deadline:
        process.kill()
        try:
            process.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            continue


def pid_alive(pid: int) -> bool:
    """Whether a process with this PID exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, IndexError):
        return False
    return state != "Z"


class Probe:
    """The test's own node on ``domain_id``: subscriptions into lists, a spinning thread."""

    def __init__(self, domain_id: int, name: str = "graph_probe") -> None:
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.received: dict[str, list[tuple[float, Any]]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.02)
            except Exception:
                return

    def record(self, msg_type: type, topic: str, qos: Any,
               keep: Callable[[Any], Any] | None = None) -> None:
        """Keep ``(receive time, keep(msg) or msg)`` of every message of ``topic``."""
        self.received[topic] = []

        def callback(msg: Any) -> None:
            with self.lock:
                self.received[topic].append((time.monotonic(), keep(msg) if keep else msg))

        self.node.create_subscription(msg_type, topic, callback, qos)

    def messages(self, topic: str, since: float = 0.0) -> list[Any]:
        with self.lock:
            return [m for t, m in self.received[topic] if t >= since]

    def status(self, name: str, since: float = 0.0) -> dict[str, str]:
        """The key/values of the newest diagnostic status ``name`` received after ``since``
        (with its text as ``message``; {} when none; /diagnostics must be recorded)."""
        for array in reversed(self.messages("/diagnostics", since=since)):
            for item in array.status:
                if item.name == name:
                    return {**{kv.key: kv.value for kv in item.values},
                            "message": item.message}
        return {}

    def servo_loops(self, since: float = 0.0) -> str:
        """One line per servo loop seen on /diagnostics since ``since``: its periods delivered
        and missed, overruns and CPU per tick, for a failure message that says whether the
        loops kept time."""
        keys = ("delivered_ratio", "missed", "overruns", "tick_duration_p99_ms",
                "tick_cpu_p50_us", "realtime")
        names = sorted({item.name for array in self.messages("/diagnostics", since=since)
                        for item in array.status if item.name.endswith(": servo loop")})
        return "\n".join(f"{name}: " + ", ".join(f"{key} {self.status(name, since).get(key)}"
                                                  for key in keys) for name in names)

    def wait_for(self, condition: Callable[[], bool], timeout: float, period: float = 0.05
                 ) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            time.sleep(period)
        return condition()

    def _call(self, srv_type: type, service: str, request: Any, timeout: float) -> Any:
        client = self.node.create_client(srv_type, service)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise TimeoutError(f"{service} not available")
            future = client.call_async(request)
            deadline = time.monotonic() + timeout
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.01)
            if not future.done():
                raise TimeoutError(f"{service} did not answer")
            return future.result()
        finally:
            self.node.destroy_client(client)

    def set_parameters(self, node_name: str, values: dict[str, Any], timeout: float = 10.0
                       ) -> list[Any]:
        """rcl_interfaces/srv/SetParameters on ``/<node>/set_parameters``: the results."""
        request = SetParameters.Request()
        request.parameters = [Parameter(name, value=value).to_parameter_msg()
                              for name, value in values.items()]
        return list(self._call(SetParameters, f"/{node_name}/set_parameters", request,
                               timeout).results)

    def get_parameters(self, node_name: str, names: list[str], timeout: float = 10.0
                       ) -> list[Any]:
        request = GetParameters.Request(names=names)
        response = self._call(GetParameters, f"/{node_name}/get_parameters", request, timeout)
        return [Parameter.from_parameter_msg(ParameterMsg(name=n, value=v)).value
                for n, v in zip(names, response.values, strict=True)]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


#: The recorded run's length [s]: ~6 s start-up, release and first fall, then juggling.
RECORDED_RUN_S = 20.0
#: The recorded run's domain index (:func:`domain`; the replay tests' area: +50..+59).
RECORDED_RUN_DOMAIN_INDEX = 13
#: Small images, so that a replay's vision node keeps up on 2 shared cores.
SMALL_IMAGES = """\
camera_node:
  ros__parameters:
    image_width: 320
    image_height: 240
    focal_length: 300.0
"""


class RecordedRun(NamedTuple):
    """A recorded run: its bag, the extra params file it ran with, the launcher's outcome and
    its log."""

    bag: Path
    params: Path
    outcome: Any
    log: str


def record_spatial_run(folder: Path) -> RecordedRun:
    """The whole spatial graph with the recorder for RECORDED_RUN_S, small images (the
    launcher stops every process)."""
    from juggler_bringup import launcher

    params = folder / "small_images.yaml"
    params.write_text(SMALL_IMAGES)
    bag, log = folder / "run.mcap", folder / "launch.log"
    plan = launcher.graph_plan("spatial", params=[params], record=bag)
    with log.open("w") as out:
        runner = launcher.Launcher(
            plan.nodes, launcher.environment(domain_id=domain(RECORDED_RUN_DOMAIN_INDEX)),
            out=out, cwd=REPO_ROOT)
        outcome = runner.run(duration=RECORDED_RUN_S)
    return RecordedRun(bag, params, outcome, log.read_text())
