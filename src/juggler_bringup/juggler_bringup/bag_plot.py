"""``juggler plot FILE --out DIR``: figures of a recorded run (PNG, matplotlib Agg).

- ``ball_height.png``: ball height z [m] of the estimate (/ball/state) and the ground truth
  (/ball/ground_truth), both nav_msgs/Odometry, against their stamps [s from the first].
- ``apex.png``: apex height per impact (/ball/apex, geometry_msgs/PointStamped; else the
  local maxima of the ground truth, else of the estimate).
- ``return_map.png``: apex k+1 against apex k, with the line juggler's analytic apex map (9)
  overlaid when the bag's /parameter_events carry the line system's parameters.
- ``joints.png``: /joint_references against /joint_states (sensor_msgs/JointState), position
  per joint, matched by name.
- With two balls (``juggler launch --balls 2``: /ball_<i>/state, /ball_<i>/apex, /impacts
  with child frame ``ball_<i>``): ``two_ball.png``, both heights, each ball's apex per impact
  and the relative phase per impact of ball 1: (t₁ − t₀) / (t₀' − t₀), t₀ and t₀' the impacts
  of ball 0 before and after it (docs/two_juggle.md).

Messages are decoded with mcap_ros2 from the schemas in the bag: no ROS type support needed.
A missing topic skips its figure (or curve) with a note; notes are returned, not printed.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from juggler_bag.reader import BagReader
from juggler_core.errors import BagError

APEX_MAP_LABEL = {"line": "analytic apex map (9)",
                  "spatial": "closed-form return map (18), over the target"}
LINE_KEYS = ("gravity", "restitution", "apex_height", "kappa1", "kappa0")


def _decoded(bag: BagReader, topic: str) -> Iterable[tuple[int, object]]:
    decode = bag.decoder(topic)
    for message in bag.messages([topic]):
        try:
            decoded = decode(message.data)
        except Exception as error:  # damaged bytes inside an intact chunk: name the message
            raise BagError(f"{bag.path}: a {topic} message at log time {message.log_time} "
                           f"does not decode: {error}") from None
        yield message.log_time, decoded


def _stamp(msg: object, log_time: int) -> float:
    header = getattr(msg, "header", None)
    if header is not None and (header.stamp.sec or header.stamp.nanosec):
        return header.stamp.sec + header.stamp.nanosec * 1e-9
    return log_time * 1e-9


def _series(bag: BagReader, topic: str, value) -> tuple[np.ndarray, np.ndarray]:
    times, values = [], []
    for log_time, msg in _decoded(bag, topic):
        times.append(_stamp(msg, log_time))
        values.append(value(msg))
    return np.asarray(times, dtype=float), np.asarray(values, dtype=float)


def relative_phases(impact_times: np.ndarray, ball_index: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Per impact of ball 1 that falls between two impacts of ball 0: its time [s] and the
    fraction of ball 0's period from the impact before it, (t₁ − t₀) / (t₀' − t₀)."""
    order = np.argsort(impact_times, kind="stable")
    times, balls = impact_times[order], ball_index[order]
    first = times[balls == 0]
    second = times[balls == 1]
    after = np.searchsorted(first, second, side="right")
    inside = (after > 0) & (after < len(first))
    t1, before, following = second[inside], first[after[inside] - 1], first[after[inside]]
    return t1, (t1 - before) / (following - before)


def _two_ball_figure(plt, bag: BagReader, origin: float, out: Path) -> Path | None:
    heights = {}
    for ball in (0, 1):
        topic = f"/ball_{ball}/state"
        if topic in bag.topics and bag.topics[topic].message_count:
            heights[ball] = _series(bag, topic, lambda m: m.pose.pose.position.z)
    if not heights:
        return None
    apexes = {ball: _series(bag, f"/ball_{ball}/apex", lambda m: m.point.z)[1]
              for ball in (0, 1) if f"/ball_{ball}/apex" in bag.topics}
    impacts = ([], [])
    if "/impacts" in bag.topics:
        for log_time, msg in _decoded(bag, "/impacts"):
            if msg.child_frame_id in ("ball_0", "ball_1"):
                impacts[0].append(_stamp(msg, log_time))
                impacts[1].append(int(msg.child_frame_id[-1]))
    t1, phase = relative_phases(np.asarray(impacts[0], dtype=float),
                                np.asarray(impacts[1], dtype=int))
    fig, axes = plt.subplots(3, 1, figsize=(9, 8.5))
    for ball, (t, z) in heights.items():
        axes[0].plot(t - origin, z, lw=1.0, label=f"ball {ball} (/ball_{ball}/state)")
    axes[0].set(xlabel="time [s]", ylabel="height z [m]", title="Two balls: heights")
    axes[0].legend(loc="upper right")
    for ball, z in apexes.items():
        axes[1].plot(np.arange(len(z)), z, "o-", ms=3, label=f"ball {ball}")
    axes[1].set(xlabel="impact k of the ball", ylabel="apex height [m]", title="Apex per impact")
    axes[1].legend(loc="upper right")
    axes[2].plot(t1 - origin, phase, "o-", ms=3)
    axes[2].set(xlabel="time [s]", ylabel="relative phase [periods]", ylim=(0.0, 1.0),
                title="Relative phase per impact of ball 1 (from /impacts)")
    fig.tight_layout()
    return _save(fig, out / "two_ball.png")


def _local_maxima(times: np.ndarray, heights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if len(heights) < 3:
        return times[:0], heights[:0]
    inner = (heights[1:-1] > heights[:-2]) & (heights[1:-1] >= heights[2:])
    index = np.nonzero(inner)[0] + 1
    return times[index], heights[index]


def parameters_from_events(bag: BagReader) -> dict[str, object]:
    """Parameter values announced on /parameter_events (new and changed), last one wins."""
    values: dict[str, object] = {}
    if "/parameter_events" not in bag.topics or not bag.topics["/parameter_events"].schema_text:
        return values
    fields = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value"}
    for _, event in _decoded(bag, "/parameter_events"):
        for parameter in list(event.new_parameters) + list(event.changed_parameters):
            kind = parameter.value.type
            if kind in fields:
                values[parameter.name] = getattr(parameter.value, fields[kind])
    return values


def _spatial_apex_map(parameters: dict[str, object]):
    """The spatial juggler's closed-form return map Φ (18) restricted to apexes over the
    target at rest: apex height k → apex height k+1, from the recorded parameters."""
    from juggler_core.errors import ParameterError
    from juggler_core.params import known_values, resolve

    from juggler_control import spatial_law, spatial_return_map
    from juggler_core import spatial_arm

    specs = spatial_arm.SPATIAL_PHYSICS_PARAMS + spatial_arm.ARM_PARAMS + spatial_law.LAW_PARAMS
    recorded = known_values(specs, parameters)
    if recorded.get("kappa0") is not None and float(recorded["kappa0"]) < 0:
        recorded["kappa0"] = None  # the nodes' "default" sentinel
    try:
        values = resolve(specs, recorded)
        law = str(parameters.get("law", "original"))
        controller = spatial_law.make_controller(spatial_law.SpatialLawConfig.from_params(
            values, law))
    except ParameterError as error:
        return None, f"analytic return map not drawn: {error}"
    target = controller.config.target_apex

    def apex_map(heights: np.ndarray) -> np.ndarray:
        return np.array([spatial_return_map.return_map(
            controller, (target[0], target[1], float(height), 0.0, 0.0)).apex[2]
            for height in heights])

    return apex_map, None


def _line_apex_map(parameters: dict[str, object]):
    """The line juggler's apex map from the recorded parameters, or None with the reason."""
    system = parameters.get("system", "line")
    if system == "spatial":
        return _spatial_apex_map(parameters)
    if system != "line":
        return None, f"no analytic apex map for the {system} system (line and spatial only)"
    missing = [k for k in LINE_KEYS[:4] if k not in parameters]
    if missing:
        return None, "analytic apex map not drawn: the bag does not record " + ", ".join(missing)
    from juggler_control import line_law

    values = {k: parameters.get(k) for k in LINE_KEYS}
    if values["kappa0"] is not None and float(values["kappa0"]) < 0:
        values["kappa0"] = None  # the nodes' "default" sentinel
    values.update(initial_height=float(values["apex_height"]), robot_lower_limit=-1e3,
                  robot_upper_limit=1e3)
    config = line_law.LineConfig.from_params(values)
    return (lambda apex: line_law.apex_map(config, apex)), None


def plot_bag(path: str | os.PathLike, out_dir: str | os.PathLike, *, progress: bool = False
             ) -> tuple[list[Path], list[str]]:
    """Write the figures of ``path`` into ``out_dir``; return (files written, notes).

    ``progress`` shows a bar on stderr (when it is a terminal) over the messages read. A
    damaged chunk is skipped with a note naming its byte offset.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise BagError(f"--out {out} is a file, not a directory")
    with BagReader(path):  # a missing or unreadable bag fails before anything is created
        pass
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise BagError(f"cannot create the directory {out}: {error.strerror or error}") \
            from None
    written: list[Path] = []
    notes: list[str] = []
    with BagReader(path, progress=progress, on_warning=notes.append) as bag:
        if bag.truncated:
            notes.append(f"the bag is truncated ({bag.problem}); plotting the complete chunks")
        start = None if bag.start_time is None else bag.start_time * 1e-9

        def have(topic: str) -> bool:
            if topic in bag.topics and bag.topics[topic].message_count:
                return True
            notes.append(f"{topic} is not in the bag: skipped")
            return False

        # a two-ball bag (ball_<i>/...): its heights and apexes are two_ball.png's, and the
        # one-ball figures are skipped without a note
        one_ball = not any(name.startswith("/ball_") and name.endswith("/state")
                           for name in bag.topics)
        height = {}
        for topic, label in (("/ball/state", "estimate"), ("/ball/ground_truth", "ground truth")):
            if one_ball and have(topic):
                height[topic] = (label, *_series(bag, topic, lambda m: m.pose.pose.position.z))
        origin = min([s[1][0] for s in height.values() if len(s[1])] or [start or 0.0])
        if height:
            fig, ax = plt.subplots(figsize=(9, 4))
            for label, t, z in height.values():
                ax.plot(t - origin, z, label=label, lw=1.0)
            ax.set(xlabel="time [s]", ylabel="ball height z [m]", title="Ball height")
            ax.legend()
            written.append(_save(fig, out / "ball_height.png"))

        apex_z, source = np.zeros(0), ""
        if not one_ball:
            pass
        elif "/ball/apex" in bag.topics and bag.topics["/ball/apex"].message_count:
            apex_z = _series(bag, "/ball/apex", lambda m: m.point.z)[1]
            source = "/ball/apex"
        else:
            for topic in ("/ball/ground_truth", "/ball/state"):
                if topic in height:
                    apex_z = _local_maxima(height[topic][1], height[topic][2])[1]
                    source = f"maxima of {topic}"
                    notes.append(f"/ball/apex is not in the bag: apexes are the {source}")
                    break
        if len(apex_z):
            fig, ax = plt.subplots(figsize=(9, 4))
            ax.plot(np.arange(len(apex_z)), apex_z, "o-", ms=3)
            ax.set(xlabel="impact k", ylabel="apex height [m]", title=f"Apex per impact ({source})")
            written.append(_save(fig, out / "apex.png"))
        if len(apex_z) >= 2:
            fig, ax = plt.subplots(figsize=(5.5, 5))
            ax.plot(apex_z[:-1], apex_z[1:], "o", ms=4, label="measured")
            low, high = float(apex_z.min()), float(apex_z.max())
            span = max(high - low, 0.05 * max(high, 1e-3))
            grid = np.linspace(max(low - span, 1e-4), high + span, 200)
            ax.plot(grid, grid, "k:", lw=0.8, label="identity")
            recorded = parameters_from_events(bag)
            apex_map, why = _line_apex_map(recorded)
            if apex_map is not None:
                label = APEX_MAP_LABEL.get(str(recorded.get("system", "line")), "analytic")
                ax.plot(grid, apex_map(grid), "r-", lw=1.2, label=label)
            else:
                notes.append(why)
            ax.set(xlabel="apex k [m]", ylabel="apex k+1 [m]", title="Return map")
            ax.legend()
            written.append(_save(fig, out / "return_map.png"))
        elif source:
            notes.append("fewer than two apexes: no return map")
        elif one_ball:
            notes.append("no apex data: no apex or return-map figure")

        joints = {}
        for topic in ("/joint_references", "/joint_states"):
            if have(topic):
                rows: dict[str, tuple[list[float], list[float]]] = {}
                for log_time, msg in _decoded(bag, topic):
                    stamp = _stamp(msg, log_time)
                    for name, position in zip(msg.name, msg.position, strict=False):
                        rows.setdefault(name, ([], []))
                        rows[name][0].append(stamp)
                        rows[name][1].append(position)
                joints[topic] = rows
        names = sorted({name for rows in joints.values() for name in rows})
        if names:
            fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.6 * len(names)), squeeze=False)
            for ax, name in zip(axes[:, 0], names, strict=True):
                for topic, style in (("/joint_references", "--"), ("/joint_states", "-")):
                    if name in joints.get(topic, {}):
                        t, q = joints[topic][name]
                        ax.plot(np.asarray(t) - origin, q, style, lw=1.0, label=topic)
                ax.set(ylabel=f"{name} [m or rad]")
                ax.legend(loc="upper right")
            axes[-1, 0].set_xlabel("time [s]")
            axes[0, 0].set_title("Joint references vs joint states")
            written.append(_save(fig, out / "joints.png"))
        two_ball = _two_ball_figure(plt, bag, origin, out)
        if two_ball is not None:
            written.append(two_ball)
        tracked = [name for name in names if all(name in joints.get(topic, {}) for topic in
                                                  ("/joint_references", "/joint_states"))]
        if tracked:
            written.append(_tracking_error_figure(plt, joints, tracked, origin, out))
    return written, notes


def _tracking_error_figure(plt, joints: dict, names: list[str], origin: float, out: Path) -> Path:
    """Reference minus state, the state interpolated at each reference's stamp, per joint."""
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.2 * len(names)), squeeze=False)
    for ax, name in zip(axes[:, 0], names, strict=True):
        ref_t, ref_q = (np.asarray(v) for v in joints["/joint_references"][name])
        state_t, state_q = (np.asarray(v) for v in joints["/joint_states"][name])
        order = np.argsort(state_t)
        inside = (ref_t >= state_t[order[0]]) & (ref_t <= state_t[order[-1]])
        error = ref_q[inside] - np.interp(ref_t[inside], state_t[order], state_q[order])
        ax.plot(ref_t[inside] - origin, error, lw=0.8)
        rms = float(np.sqrt(np.mean(error**2))) if len(error) else float("nan")
        ax.set(ylabel=f"{name} error", title=f"{name}: RMS {rms:.2e} (m or rad)")
    axes[-1, 0].set_xlabel("time [s]")
    return _save(fig, out / "tracking_error.png")


def _save(fig: object, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
