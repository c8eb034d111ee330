"""The launcher: the graph's nodes as separate processes, supervised, with a run summary.

    plan = graph_plan("spatial", law="modified", params=["my.yaml"], record="run.mcap")
    with Launcher(plan.nodes, environment()) as launcher:
        outcome = launcher.run(duration=30.0)

Each node is started as ``python -m <module> --ros-args -r __node:=<name> --params-file ...
-p system:=... -p law:=...`` in its own session (so a terminal's Ctrl-C reaches only the
launcher, which then stops the nodes in order), with the ROS environment of
:func:`environment`. Their output is streamed line by line, prefixed ``[name]``.

Stopping (end of ``duration``, SIGINT/SIGTERM to the launcher, or a node that died): SIGINT to
every node, then SIGTERM after ``stop_timeout``, then SIGKILL; every child is waited for, so no
process is left behind. A node that exits before it was asked to is a failure: the launcher
stops the others and its exit code is 1.

The summary (:class:`SummaryCollector`) listens to ``ball/apex`` and ``/diagnostics`` in the
launcher's own rclpy node: impacts, apex height mean and spread, balls lost, and each servo
loop's achieved rate, delivered periods and jitter (the nodes' final diagnostics at exit).
With several balls it listens to ``ball_<i>/apex`` and adds each ball's apex mean and spread
and the relative phase at each impact (juggler_bringup.systems._two_ball.relative_phases, from
the impact stamps) against ``phase_target``: its error's mean and p95 (fractions of the
period).
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

from juggler_core.errors import ConfigFileError, ParameterError

from juggler_bringup import graph_params, ros_environment
from juggler_core import registry

SYSTEMS = registry.names()
LAWS = tuple(dict.fromkeys(law for name in SYSTEMS for law in registry.get(name).laws))
REPO_CONFIG = Path(__file__).resolve().parents[3] / "config"


@dataclass(frozen=True)
class NodeSpec:
    """One node process: its name (log prefix, ``__node``), module and arguments."""

    name: str
    module: str
    executable: str  # the console script (``ros2 run <package> <executable>``)
    package: str
    arguments: tuple[str, ...] = ()  # before --ros-args (the recorder's flags)
    ros_arguments: tuple[str, ...] = ()
    env: tuple[tuple[str, str], ...] = ()  # added to the launcher's environment (transport)

    def command(self, python: str = sys.executable) -> list[str]:
        return [python, "-m", self.module, *self.arguments, "--ros-args",
                "-r", f"__node:={self.name}", *self.ros_arguments]


@dataclass(frozen=True)
class GraphPlan:
    system: str
    law: str
    params_files: tuple[Path, ...]
    nodes: tuple[NodeSpec, ...]
    balls: int = 1
    phase_target: float | None = None  # with several balls: the mirror-law node's


def config_dir() -> Path:
    """``config/`` of the source tree, or ``share/juggler_bringup/config`` of an install."""
    if REPO_CONFIG.is_dir():
        return REPO_CONFIG
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("juggler_bringup")) / "config"
    except (ImportError, LookupError, ValueError):
        return REPO_CONFIG


def params_files(system: str, extra: Sequence[str | Path] = ()) -> tuple[Path, ...]:
    """graph.yaml, <system>.yaml, cameras.yaml, vision.yaml (those present), then ``extra``:
    later files override earlier ones."""
    folder = config_dir()
    files = [folder / name for name in ("graph.yaml", f"{system}.yaml", "cameras.yaml",
                                        "vision.yaml") if (folder / name).is_file()]
    for path in map(Path, extra):
        if path.is_dir():
            raise ConfigFileError(f"{path}: is a folder, not a params file")
        if not path.is_file():
            raise ConfigFileError(f"{path}: no such params file")
        files.append(path.resolve())
    return tuple(files)


def foxglove_node(address: str) -> NodeSpec:
    """The Foxglove bridge (juggler_foxglove) serving on ``address`` ([HOST:]PORT)."""
    from juggler_foxglove.forwarding import parse_address

    host, port = parse_address(address, name="foxglove")
    return NodeSpec("foxglove_bridge", "juggler_foxglove.bridge_node", "foxglove_bridge",
                    "juggler_foxglove", ros_arguments=("-p", f"address:={host}:{port}"))


def with_transport(nodes: Sequence[NodeSpec], transport: str, env: Mapping[str, str],
                   folder: Path) -> tuple[NodeSpec, ...]:
    """``nodes`` with the Fast DDS profile of ``transport`` (juggler_bringup.transport) in
    their environment; profiles of ``tcp-tls`` are written into ``folder``."""
    from juggler_bringup import transport as transports

    extra = transports.node_environments(transport, [n.name for n in nodes], env, folder)
    return tuple(replace(node, env=tuple(sorted(extra[node.name].items()))) for node in nodes)


def graph_plan(system: str, law: str = "original", params: Sequence[str | Path] = (),
               record: str | Path | None = None, sim: bool = True,
               overrides: Mapping[str, str] | None = None,
               foxglove: str | None = None,
               record_exclude: str | None = None, balls: int = 1) -> GraphPlan:
    """The nodes of one run of the graph, its whole configuration checked first.

    ``balls`` > 1 (the two-juggle): ``balls`` goes to every node that declares it (sim,
    mirror-law and vision node), whose tables are then the multi-ball ones, and the vision
    node's ``ball_set_positions`` are the law's per-ball targets (unless ``--set`` gives
    them). The params files may hold the one-ball names too (config/ serves both).

    ``foxglove``: also the bridge, on that address; ``record``: also the recorder, writing
    every topic (but those matching ``record_exclude``) there. ``overrides`` (``--set``)
    go to every node of the plan that declares the name, as the type it declares.

    Raises:
        ParameterError: a name no node of the plan declares, a value that the node it goes
            to would refuse (by its spec or its own check: the controller and its start, the
            world, the tracker, the rig), naming the parameter and the node.
        ConfigFileError: a missing, unreadable or non-mapping params file, or names in one
            that no node of the system declares.
    """
    if isinstance(balls, bool) or not isinstance(balls, int):
        raise ParameterError("balls", f"'{balls}' is not a whole number")
    registry.get(system, balls).check_law(law)
    files = params_files(system, params)
    tables = graph_params.node_tables(system, balls)
    in_process = graph_params.in_process_names(system)  # config/<system>.yaml serves both
    if balls > 1:  # ... and the one-ball graph's (apex_azimuth, apex_x)
        in_process |= graph_params.graph_names(system)
    for path in files:
        graph_params.check_file_names(path, tables, system, also=in_process)
    overrides = dict(overrides or {})
    for name, flag in (("system", "the SYSTEM argument"), ("law", "--law"),
                       ("balls", "--balls")):
        if name in overrides:
            raise ParameterError(name, f"is given by {flag}, not by --set")
    names = ["vision_node", "mirror_law_node"]
    if sim:  # the simulated world and its stereo rig (a real arm and real cameras replace both)
        names += ["camera_node", "sim_node"]
    if record is not None:
        names.insert(0, "recorder")
    if foxglove is not None:
        names.append("foxglove_bridge")
        if "foxglove_bridge" not in tables:
            raise ParameterError("foxglove", "the bridge (juggler_foxglove) is not installed")
    planned = [tables[name] for name in names]
    for name in overrides:
        if not graph_params.declared_by(name, planned):
            raise ParameterError(name, "no node of this graph declares it (nodes: "
                                 f"{', '.join(names)})")
    if record_exclude is not None:
        try:
            re.compile(record_exclude)
        except re.error as error:
            raise ParameterError("record-exclude", f"not a regular expression ({error})") \
                from None

    def arguments(node: str, node_files: Sequence[Path], settings: Mapping[str, Any]
                  ) -> tuple[str, ...]:
        # Validated as the node would, then given as `-p node:name:=value` (the node's name
        # as prefix: it beats a params file's entries, whatever the file says).
        table = tables[node]
        values = graph_params.node_values(table, node_files, settings)
        result: list[str] = []
        for path in node_files:
            result += ["--params-file", str(path)]
        for name in settings:
            spec = table.table.get(name)
            if spec is not None:
                text = graph_params.ros_value_text(spec, values[name])
                result += ["-p", f"{node}:{name}:={text}"]
        return tuple(result)

    settings: dict[str, Any] = {"system": system, "law": law, **overrides}
    phase_target = None
    if balls > 1:
        settings["balls"] = balls
        law_values = graph_params.node_values(tables["mirror_law_node"], files, settings)
        phase_target = float(law_values["phase_target"])
        if "ball_set_positions" not in overrides:
            settings["ball_set_positions"] = graph_params.ball_set_positions(system,
                                                                             law_values)
    nodes = [
        NodeSpec("vision_node", "juggler_vision.vision_node", "vision_node", "juggler_vision",
                 ros_arguments=arguments("vision_node", files, settings)),
        NodeSpec("mirror_law_node", "juggler_control.control_node", "mirror_law_node",
                 "juggler_control", ros_arguments=arguments("mirror_law_node", files, settings)),
    ]
    if sim:
        nodes.append(NodeSpec("camera_node", "juggler_sim.camera_node", "camera_node",
                              "juggler_sim", ros_arguments=arguments("camera_node", files,
                                                                     settings)))
        nodes.append(NodeSpec("sim_node", "juggler_sim.sim_node", "sim_node", "juggler_sim",
                              ros_arguments=arguments("sim_node", files, settings)))
    if record is not None:
        exclude = () if record_exclude is None else ("--exclude", record_exclude)
        nodes.insert(0, NodeSpec("recorder", "juggler_bag.recorder_node",
                                 "recorder_node", "juggler_bag",
                                 arguments=("--all", *exclude, "-o", str(record)),
                                 # graph.yaml's recorder section: its `priority`
                                 ros_arguments=arguments("recorder", files, overrides)))
    if foxglove is not None:
        bridge = foxglove_node(foxglove)
        address = bridge.ros_arguments[1].partition(":=")[2]
        extra = arguments("foxglove_bridge", (), {**overrides, "address": address})
        nodes.append(replace(bridge, ros_arguments=(*bridge.ros_arguments,
                                                    *_without_address(extra))))
    return GraphPlan(system, law, files, tuple(nodes), balls, phase_target)


def _without_address(arguments: Sequence[str]) -> tuple[str, ...]:
    """``-p`` pairs of ``arguments`` but the address (the bridge's own ``-p address:=``)."""
    pairs = list(zip(arguments[::2], arguments[1::2], strict=True))
    return tuple(item for flag, value in pairs if ":address:=" not in value
                 for item in (flag, value))


def check_record_path(path: str | Path) -> Path:
    """The ``--record`` file: a new file in an existing, writable folder (the recorder never
    overwrites a bag, and no folder is made behind the user's back).

    Raises:
        ParameterError: ``record``: empty, a folder, an existing file, a missing or
            unwritable folder (one line).
    """
    from juggler_bringup.options import output_path

    return output_path(str(path), suffixes=None, what="record", overwrite=False)


def environment(base: Mapping[str, str] | None = None, domain_id: int | None = None
                ) -> dict[str, str]:
    """The nodes' environment: DDS on loopback unless the caller chose otherwise, the domain,
    ament's prefix (the venv, where the message packages live), unbuffered output."""
    env = dict(os.environ if base is None else base)
    ros_environment.defaults(env)
    env.pop("ROS_LOCALHOST_ONLY", None)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    env.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "0")
    return env


#: prctl(2) option: the signal a process gets when its parent dies.
PR_SET_PDEATHSIG = 1
#: What an orphaned node gets: SIGTERM, its ordinary clean stop (node_main ends the process
#: within SHUTDOWN_DEADLINE_S whatever rclpy does; the recorder closes its bag first).
PARENT_DEATH_SIGNAL = signal.SIGTERM


def die_with_parent() -> Any:
    """A ``preexec_fn`` that makes the child get :data:`PARENT_DEATH_SIGNAL` when the
    launcher dies, even by SIGKILL (Linux ``prctl(PR_SET_PDEATHSIG)``); None elsewhere.

    The child is in its own session (a terminal's Ctrl-C reaches only the launcher), so
    nothing else would end it. prctl is resolved here, in the parent: the child runs only
    the call (no import, no allocation that another thread's lock could block) and, if the
    launcher died before it, signals itself. The death signal is sent when the *thread*
    that started the child ends: start the nodes from the thread that lives as long as the
    launcher (the main thread of ``juggler launch``).
    """
    if not sys.platform.startswith("linux"):
        return None
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong,
                      ctypes.c_ulong]
    prctl.restype = ctypes.c_int
    parent = os.getpid()
    death_signal = int(PARENT_DEATH_SIGNAL)

    def set_death_signal() -> None:
        prctl(PR_SET_PDEATHSIG, death_signal, 0, 0, 0)
        if os.getppid() != parent:  # the launcher is already gone
            os.kill(os.getpid(), death_signal)

    return set_death_signal


@dataclass
class NodeOutcome:
    name: str
    pid: int
    returncode: int | None = None
    died: bool = False  # exited before it was asked to stop
    killed: bool = False  # needed SIGKILL


@dataclass
class RunOutcome:
    nodes: list[NodeOutcome] = field(default_factory=list)
    reason: str = ""  # duration | signal | node died

    @property
    def failed(self) -> bool:
        return any(node.died or node.killed for node in self.nodes)


class Launcher:
    """Start, stream, supervise and stop the node processes (see the module docstring)."""

    def __init__(self, nodes: Sequence[NodeSpec], env: Mapping[str, str],
                 out: IO[str] | None = None, stop_timeout: float = 3.0,
                 cwd: str | Path | None = None) -> None:
        if not (isinstance(stop_timeout, int | float) and math.isfinite(stop_timeout)
                and stop_timeout > 0):
            raise ParameterError("stop-timeout", f"{stop_timeout} s: must be a positive, "
                                 "finite number of seconds")
        self._specs = list(nodes)
        self._env = dict(env)
        self._out = sys.stdout if out is None else out
        self._stop_timeout = stop_timeout
        self._cwd = cwd
        self._processes: list[tuple[NodeSpec, subprocess.Popen]] = []
        self._readers: list[threading.Thread] = []
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self.stop_reason = ""
        self._stopping = False

    # -- starting and streaming -------------------------------------------------------------
    def start(self) -> None:
        from juggler_core.ros.shm import remove_stale_files

        removed = remove_stale_files()  # a dead run's DDS ports would stall the servo loops
        if removed:
            self.log(f"removed {removed} stale Fast DDS shared-memory files")
        for spec in self._specs:
            process = subprocess.Popen(
                spec.command(), env={**self._env, **dict(spec.env)}, cwd=self._cwd,
                stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                text=True, bufsize=1,
                start_new_session=True, preexec_fn=die_with_parent())
            self._processes.append((spec, process))
            reader = threading.Thread(target=self._stream, args=(spec.name, process),
                                      name=f"log-{spec.name}", daemon=True)
            reader.start()
            self._readers.append(reader)
            self.log(f"started {spec.name} (pid {process.pid})")

    @property
    def pids(self) -> dict[str, int]:
        return {spec.name: process.pid for spec, process in self._processes}

    def log(self, line: str, prefix: str = "launch") -> None:
        with self._write_lock:
            self._out.write(f"[{prefix}] {line.rstrip()}\n")
            self._out.flush()

    def _stream(self, name: str, process: subprocess.Popen) -> None:
        assert process.stdout is not None
        for line in process.stdout:
            self.log(line, name)

    # -- supervising -----------------------------------------------------------------------
    def request_stop(self, reason: str) -> None:
        if not self.stop_reason:
            self.stop_reason = reason
        self._stop.set()

    def wait(self, duration: float | None = None) -> str:
        """Until ``duration`` passes, :meth:`request_stop` is called or a node exits."""
        deadline = None if duration is None else time.monotonic() + duration
        while not self._stop.is_set():
            for spec, process in self._processes:
                if process.poll() is not None:
                    self.request_stop(f"{spec.name} died (exit code {process.returncode})")
            if deadline is not None and time.monotonic() >= deadline:
                self.request_stop("duration")
            self._stop.wait(0.1)
        return self.stop_reason

    def stop(self) -> RunOutcome:
        """SIGINT, then SIGTERM, then SIGKILL; wait for every child. The recorder (if any) is
        stopped last, once the nodes it records are gone."""
        outcome = RunOutcome(reason=self.stop_reason)
        alive_before = {spec.name: process.poll() is None for spec, process in self._processes}
        self._stopping = True
        killed: set[int] = set()
        nodes = [p for s, p in self._processes if s.name != "recorder"]
        recorders = [p for s, p in self._processes if s.name == "recorder"]
        for group in (nodes, recorders):
            killed |= self._stop_group(group)
        for spec, process in self._processes:
            outcome.nodes.append(NodeOutcome(
                spec.name, process.pid, process.returncode,
                died=not alive_before[spec.name], killed=process.pid in killed))
        for reader in self._readers:
            reader.join(timeout=1.0)
        return outcome

    def _stop_group(self, processes: list[subprocess.Popen]) -> set[int]:
        killed: set[int] = set()
        for process in processes:
            self._signal(process, signal.SIGINT)
        for sig, timeout in ((signal.SIGTERM, self._stop_timeout),
                             (signal.SIGKILL, self._stop_timeout), (None, 2.0)):
            deadline = time.monotonic() + timeout
            for process in processes:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    process.wait(timeout=max(0.0, deadline - time.monotonic()))
            pending = [p for p in processes if p.poll() is None]
            if not pending:
                break
            for process in pending:
                if sig is None:  # unkillable (uninterruptible sleep): say so, never hang
                    self.log(f"pid {process.pid} did not exit")
                    continue
                self.log(f"pid {process.pid} still running: {signal.Signals(sig).name}")
                self._signal(process, sig)
                if sig == signal.SIGKILL:
                    killed.add(process.pid)
        return killed

    @staticmethod
    def _signal(process: subprocess.Popen, sig: int) -> None:
        if process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, sig)

    def run(self, duration: float | None = None) -> RunOutcome:
        """Start, wait, stop (the stop always happens)."""
        try:
            self.start()
            self.wait(duration)
        finally:
            outcome = self.stop()
        return outcome

    def __enter__(self) -> Launcher:
        return self

    def __exit__(self, *_exc: Any) -> None:
        if not self._stopping and self._processes:
            self.stop()


class SignalsToStop:
    """SIGINT/SIGTERM to the launcher call ``launcher.request_stop`` (restored on exit)."""

    def __init__(self, launcher: Launcher) -> None:
        self._launcher = launcher
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> SignalsToStop:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, _frame: Any) -> None:
        self._launcher.request_stop(signal.Signals(signum).name)

    def __exit__(self, *_exc: Any) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


#: Per status (the part after ``NODE: ``), the counters of inputs a node refused.
REFUSAL_COUNTERS = {
    "watchdog": ("refused_estimates", "bad_estimates"),
    "references": ("refused_references", "ignored_messages"),
    "tracker": ("bad_frames", "refused_camera_infos", "refused_estimates"),
    "cameras": ("refused_triggers",),
}


class SummaryCollector:
    """The run's figures, from what the graph publishes (its own rclpy context and thread).

    Listens to ``ball/apex`` (one message per impact) and ``/diagnostics`` (the newest status
    of each name is kept: the nodes publish a final one when they stop).
    """

    def __init__(self, settle_impacts: int = 5, balls: int = 1,
                 phase_target: float | None = None) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped
        from juggler_core.ros import qos

        self._rclpy = rclpy
        self._context = rclpy.Context()
        rclpy.init(args=[], context=self._context,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self._node = rclpy.create_node("launch_summary", context=self._context)
        self.balls = balls
        self.phase_target = phase_target
        if balls == 1:
            self._node.create_subscription(PointStamped, "ball/apex", self._apex, qos.EVENTS)
        for ball in range(balls if balls > 1 else 0):
            self._node.create_subscription(
                PointStamped, f"ball_{ball}/apex",
                lambda msg, ball=ball: self._ball_apex(ball, msg), qos.EVENTS)
        self.ball_apexes: list[tuple[int, int, float]] = []  # (stamp [ns], ball, height [m])
        self._node.create_subscription(DiagnosticArray, "/diagnostics", self._diagnostics,
                                       qos.DIAGNOSTICS)
        self._executor = rclpy.executors.SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self.apexes: list[tuple[int, float]] = []
        self.statuses: dict[str, dict[str, str]] = {}
        self.settle_impacts = settle_impacts
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name="summary", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self._executor.spin_once(timeout_sec=0.05)
            except Exception:  # context shut down under us: the run is over
                return

    def _apex(self, msg: Any) -> None:
        with self._lock:
            self.apexes.append((msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec,
                                float(msg.point.z)))

    def _ball_apex(self, ball: int, msg: Any) -> None:
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        with self._lock:
            self.apexes.append((stamp, float(msg.point.z)))
            self.ball_apexes.append((stamp, ball, float(msg.point.z)))

    def _diagnostics(self, msg: Any) -> None:
        with self._lock:
            for item in msg.status:
                self.statuses[item.name] = {kv.key: kv.value for kv in item.values}

    def close(self, linger: float = 0.3) -> None:
        time.sleep(linger)
        self._stop.set()
        self._thread.join(timeout=1.0)
        self._node.destroy_node()
        self._rclpy.try_shutdown(context=self._context)

    def summary(self) -> dict[str, Any]:
        """Flat figures with units in the keys (JSON-able)."""
        with self._lock:
            heights = [z for _t, z in sorted(self.apexes)]
            statuses = dict(self.statuses)
            ball_apexes = sorted(self.ball_apexes)
        settled = heights[self.settle_impacts:] if len(heights) > self.settle_impacts else []
        figures: dict[str, Any] = {"impacts": len(heights)}
        if settled:
            mean = sum(settled) / len(settled)
            spread = (sum((z - mean) ** 2 for z in settled) / len(settled)) ** 0.5
            figures.update(apex_mean_m=mean, apex_std_m=spread,
                           apex_min_m=min(settled), apex_max_m=max(settled))
        if self.balls > 1:
            figures.update(self._ball_figures(ball_apexes))
        for name, values in statuses.items():
            node, _, part = name.partition(": ")
            if part == "world":
                figures["balls_lost"] = int(values.get("balls_lost", 0))
                figures["sim_impacts"] = int(values.get("impacts", 0))
                for ball in range(self.balls if self.balls > 1 else 0):
                    if f"ball_{ball}_lost" in values:
                        figures[f"ball_{ball}_lost"] = int(values[f"ball_{ball}_lost"])
            elif part == "servo loop":
                for key in ("achieved_rate_hz", "delivered_ratio", "jitter_p99_ms", "missed",
                            "early_ticks", "tick_cpu_mean_us", "tick_cpu_p50_us",
                            "tick_cpu_p99_us"):
                    if key in values:
                        figures[f"{node}_{key}"] = float(values[key])
            elif part == "latency":
                for key, value in values.items():
                    if key.endswith("_ms"):
                        figures[key] = float(value)
            elif part in ("cameras", "tracker"):  # camera node, vision node: their timings
                for key, value in values.items():
                    if key.endswith("_ms"):
                        figures[f"{node}_{key}"] = float(value)
            for key in REFUSAL_COUNTERS.get(part, ()):  # bad input, refused at a node's edge
                if key in values:
                    figures[f"{node}_{key}"] = int(float(values[key]))
        return figures


    def _ball_figures(self, ball_apexes: list[tuple[int, int, float]]) -> dict[str, Any]:
        """Each ball's settled apex figures, and the relative phase at each impact after
        both balls have settled (wrapped error against ``phase_target``)."""
        from juggler_bringup.systems._two_ball import relative_phases

        figures: dict[str, Any] = {"balls": self.balls}
        settled_from = 0
        for ball in range(self.balls):
            rows = [row for row in ball_apexes if row[1] == ball]
            figures[f"ball_{ball}_impacts"] = len(rows)
            settled = [z for _t, _b, z in rows[self.settle_impacts:]]
            if len(rows) > self.settle_impacts:
                settled_from = max(settled_from, rows[self.settle_impacts][0])
            if settled:
                mean = sum(settled) / len(settled)
                figures[f"ball_{ball}_apex_mean_m"] = mean
                figures[f"ball_{ball}_apex_std_m"] = (
                    sum((z - mean) ** 2 for z in settled) / len(settled)) ** 0.5
        if self.balls != 2 or self.phase_target is None:
            return figures
        impacts = [_Hit(t * 1e-9, b) for t, b, _z in ball_apexes]
        phases = [(hit.time, phase) for hit, phase in
                  zip(impacts, relative_phases(impacts, math.nan), strict=True)
                  if phase is not None and math.isfinite(phase)
                  and hit.time >= settled_from * 1e-9]
        if phases:
            errors = sorted(abs((phase - self.phase_target + 0.5) % 1.0 - 0.5)
                            for _t, phase in phases)
            signed = [(phase - self.phase_target + 0.5) % 1.0 - 0.5 for _t, phase in phases]
            figures.update(
                phase_target=self.phase_target, phase_samples=len(phases),
                relative_phase_mean=sum(p for _t, p in phases) / len(phases),
                phase_error_mean=sum(signed) / len(signed),
                phase_error_p95=errors[min(len(errors) - 1, math.ceil(0.95 * len(errors)) - 1)],
                phase_error_max=errors[-1])
        return figures


@dataclass(frozen=True)
class _Hit:
    """An impact as :func:`relative_phases` reads it: time [s] and ball."""

    time: float
    ball_index: int


def format_summary(figures: Mapping[str, Any]) -> list[str]:
    """The summary as the lines ``juggler launch`` prints."""
    lines = [f"impacts: {figures.get('impacts', 0)}"]
    if "apex_mean_m" in figures:
        lines.append(f"apex height: mean {figures['apex_mean_m']:.4f} m, spread (std) "
                     f"{figures['apex_std_m']:.4f} m, range {figures['apex_min_m']:.4f} to "
                     f"{figures['apex_max_m']:.4f} m")
    for ball in range(int(figures.get("balls", 1))):  # per-ball keys only with several
        if f"ball_{ball}_apex_mean_m" in figures:
            lost = figures.get(f"ball_{ball}_lost")
            lines.append(f"ball {ball}: {figures[f'ball_{ball}_impacts']} impacts, apex mean "
                         f"{figures[f'ball_{ball}_apex_mean_m']:.4f} m, spread (std) "
                         f"{figures[f'ball_{ball}_apex_std_m']:.4f} m"
                         + (f", lost {lost}" if lost is not None else ""))
    if "phase_error_p95" in figures:
        lines.append(f"relative phase: mean {figures['relative_phase_mean']:.4f} (target "
                     f"{figures['phase_target']:g}), error mean "
                     f"{figures['phase_error_mean']:+.4f}, p95 |error| "
                     f"{figures['phase_error_p95']:.4f} of the period "
                     f"({figures['phase_samples']} impacts)")
    lines.append(f"balls lost: {figures.get('balls_lost', 'unknown')}")
    for node in ("sim_node", "mirror_law_node"):
        rate = figures.get(f"{node}_achieved_rate_hz")
        if rate is not None:
            delivered = 100.0 * figures.get(f"{node}_delivered_ratio", 0.0)
            jitter = figures.get(f"{node}_jitter_p99_ms", 0.0)
            lines.append(f"{node} servo rate: {rate:.1f} Hz, {delivered:.2f} % of periods "
                         f"delivered, p99 jitter {jitter:.3f} ms")
    refused = {key: value for key, value in figures.items()
               if key.split("_node_", 1)[-1] in {c for cs in REFUSAL_COUNTERS.values()
                                                  for c in cs} and value}
    if refused:
        lines.append("refused inputs: " + ", ".join(f"{key} {value}"
                                                    for key, value in sorted(refused.items())))
    if "estimate_to_reference_p99_ms" in figures:
        total = figures.get("exposure_to_reference_p99_ms")
        lines.append(f"latency p99: exposure to estimate "
                     f"{figures['exposure_to_estimate_p99_ms']:.2f} ms, estimate to reference "
                     f"{figures['estimate_to_reference_p99_ms']:.2f} ms"
                     + (f", exposure to first reference {total:.2f} ms" if total else ""))
    return lines
