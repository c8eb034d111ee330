"""The vision node over DDS on loopback: rendered image pairs + CameraInfo in, /ball/state out."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import rclpy
from conftest import REPO_ROOT
from diagnostic_msgs.msg import DiagnosticArray
from juggler_core.ballistics import flight
from juggler_sim.camera_publisher import StereoPublisher, image_message
from juggler_sim.cameras import CameraRigConfig, StereoRig
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import Image
from two_ball_scene import two_ball_juggle

GRAVITY = 9.81
START_NS = 50_000_000_000  # stamps of the synthetic run start at 50 s


def _bouncing(t: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Ball bouncing elastically on the plane z = 0.3 m (period 0.6 s): state at ``t``, and the
    time since the last bounce."""
    period = 0.6
    phase = t % period
    position, velocity = flight([0.5, 0.01, 0.3], [0.0, 0.0, 0.5 * GRAVITY * period], phase,
                                GRAVITY)
    return position, velocity, phase


def _stop(process: subprocess.Popen) -> int | None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=5.0)
            return None
    return process.returncode


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_vision_node_estimates_the_ball_from_published_images() -> None:
    env = dict(os.environ)
    command = [sys.executable, "-m", "juggler_vision.vision_node", "--ros-args",
               "--params-file", str(REPO_ROOT / "config" / "vision.yaml")]
    process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = None
    try:
        node = rclpy.create_node("vision_node_test", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        rig = StereoRig(CameraRigConfig(), seed=5)
        publisher = StereoPublisher(node, rig)
        raw_left = node.create_publisher(Image, "camera/left/image_raw", 5)
        states: list[Odometry] = []
        reports: list[DiagnosticArray] = []
        node.create_subscription(Odometry, "ball/state", states.append, 10)
        node.create_subscription(DiagnosticArray, "/diagnostics", reports.append, 10)
        # wait until the node is up and subscribed
        deadline = time.monotonic() + 30.0
        while node.count_subscribers("camera/left/image_raw") < 1:
            assert process.poll() is None, process.stdout.read()
            assert time.monotonic() < deadline, "vision node did not subscribe"
            executor.spin_once(timeout_sec=0.05)
        frame_period = 1.0 / 60.0
        truth: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}
        for k in range(240):  # 4 s of frames, paced at about 60 Hz
            t = k * frame_period
            stamp_ns = START_NS + round(t * 1e9)
            position, velocity, phase = _bouncing(t)
            truth[stamp_ns] = (position, velocity, phase)
            left = rig.render(rig.left, position)
            right = rig.render(rig.right, position)
            if k in (100, 102, 104):  # colour images and wrong-size ones: counted, not fatal
                bad = image_message(np.zeros((480, 640 * 3), np.uint8), stamp_ns, "x")
                bad.encoding, bad.width, bad.step = "rgb8", 640, 640 * 3
                raw_left.publish(bad)
                publisher.publish_frame(stamp_ns, None, right)
            elif k in (101, 103, 105):
                publisher.publish_frame(stamp_ns, np.zeros((240, 320), np.uint8), right)
            else:
                publisher.publish_frame(stamp_ns, left, right)
            until = time.monotonic() + frame_period
            while time.monotonic() < until:
                executor.spin_once(timeout_sec=0.002)
        # a refused parameter change, with a reason
        client = node.create_client(SetParameters, "/vision_node/set_parameters")
        assert client.wait_for_service(timeout_sec=10.0)
        request = SetParameters.Request(parameters=[Parameter(
            name="rig_orientation", value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[0.0] * 4))])
        future = client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        result = future.result().results[0]
        assert not result.successful and "rig_orientation" in result.reason
        end = time.monotonic() + 2.5  # collect the last states and one diagnostics report
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        code = _stop(process)
    output = process.stdout.read()
    assert code == 0, output
    assert "image refused" in output
    assert len(states) > 150, output
    position_errors, velocity_errors = [], []
    for state in states:
        stamp_ns = state.header.stamp.sec * 1_000_000_000 + state.header.stamp.nanosec
        assert state.header.frame_id == "world" and state.child_frame_id == "ball"
        position, velocity, phase = truth[stamp_ns]
        if phase < 0.1 or stamp_ns < START_NS + 300_000_000:
            continue  # just after a bounce or at the start: the velocity is still converging
        p, v = state.pose.pose.position, state.twist.twist.linear
        position_errors.append(np.linalg.norm([p.x, p.y, p.z] - position))
        velocity_errors.append(np.linalg.norm([v.x, v.y, v.z] - velocity))
        covariance = np.array(state.pose.covariance).reshape(6, 6)
        assert 0 < covariance[2, 2] < 1e-4
    assert np.median(position_errors) < 3e-3
    assert np.max(position_errors) < 2e-2
    assert np.median(velocity_errors) < 0.05
    statuses = [s for r in reports for s in r.status if s.name == "vision_node: tracker"]
    assert statuses, "no diagnostics"
    values = {kv.key: kv.value for kv in statuses[-1].values}
    assert int(values["bad_frames"]) >= 2, values
    assert values["track_state"] == "tracking"
    rates = [float(kv.value) for s in statuses for kv in s.values if kv.key == "frame_rate_hz"]
    assert max(rates) > 30.0


@pytest.mark.ros
@pytest.mark.timeout(150)
def test_vision_node_tracks_two_balls_on_their_own_topics() -> None:
    """balls = 2: the rendered two-juggle in, ball_0/state and ball_1/state out (child frames
    ball_0, ball_1), each on its own ball; no ball/state; per-ball diagnostics."""
    env = dict(os.environ)
    command = [sys.executable, "-m", "juggler_vision.vision_node", "--ros-args",
               "--params-file", str(REPO_ROOT / "config" / "vision.yaml"),
               "-p", "vision_node:balls:=2"]
    process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = None
    juggle = two_ball_juggle(4.0, seed=2)
    states: dict[str, list[Odometry]] = {"ball/state": [], "ball_0/state": [],
                                         "ball_1/state": []}
    reports: list[DiagnosticArray] = []
    try:
        node = rclpy.create_node("vision_node_two_ball_test", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        rig = StereoRig(CameraRigConfig(), seed=6)
        publisher = StereoPublisher(node, rig)
        for topic, received in states.items():
            node.create_subscription(Odometry, topic, received.append, 10)
        node.create_subscription(DiagnosticArray, "/diagnostics", reports.append, 10)
        deadline = time.monotonic() + 30.0
        while node.count_subscribers("camera/left/image_raw") < 1:
            assert process.poll() is None, process.stdout.read()
            assert time.monotonic() < deadline, "vision node did not subscribe"
            executor.spin_once(timeout_sec=0.05)
        frame_period = 1.0 / 60.0
        truth: dict[int, np.ndarray] = {}
        for k in range(1, 181):  # 3 s of frames, paced at about 60 Hz
            t = k * frame_period
            stamp_ns = START_NS + round(t * 1e9)
            positions, _ = juggle.balls(t)
            truth[stamp_ns] = positions
            paddle = juggle.paddle(t)
            publisher.publish_frame(stamp_ns, rig.render(rig.left, positions, paddle),
                                    rig.render(rig.right, positions, paddle))
            until = time.monotonic() + frame_period
            while time.monotonic() < until:
                executor.spin_once(timeout_sec=0.002)
        end = time.monotonic() + 2.5  # the last states and one diagnostics report
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        code = _stop(process)
    output = process.stdout.read()
    assert code == 0, output
    assert not states["ball/state"]
    for identity in (0, 1):
        received = states[f"ball_{identity}/state"]
        assert len(received) > 120, output
        errors, to_other = [], []
        for state in received:
            assert state.header.frame_id == "world"
            assert state.child_frame_id == f"ball_{identity}"
            stamp_ns = state.header.stamp.sec * 1_000_000_000 + state.header.stamp.nanosec
            p = state.pose.pose.position
            position = np.array([p.x, p.y, p.z])
            errors.append(np.linalg.norm(position - truth[stamp_ns][identity]))
            to_other.append(np.linalg.norm(position - truth[stamp_ns][1 - identity]))
        # Each estimate is on its own ball, never on the other; a new track's first few
        # estimates (velocity from two frames, perhaps one dropped) may be off by centimetres.
        assert np.all(np.array(errors) < np.array(to_other)), (errors, to_other)
        assert np.median(errors) < 3e-3 and np.max(errors[10:]) < 3e-2, errors[:20]
    statuses = [s for r in reports for s in r.status if s.name == "vision_node: tracker"]
    assert statuses, "no diagnostics"
    values = {kv.key: kv.value for kv in statuses[-1].values}
    assert values["balls"] == "2" and int(values["births"]) >= 2, values
    assert {values["ball_0_track_state"], values["ball_1_track_state"]} <= {"tracking",
                                                                           "tentative"}


def test_an_estimate_becomes_the_odometry_rclpy_would_send() -> None:
    """odometry_floats + the hand-built CDR: the position and velocity blocks of the filter's
    covariance, rotations unknown; a non-finite estimate gives nothing to publish."""
    from juggler_core.ros.cdr import OdometryCdr
    from juggler_vision.estimator import BallEstimate, TrackState
    from juggler_vision.vision_node import UNKNOWN_ROTATION_VARIANCE, odometry_floats
    from rclpy.serialization import deserialize_message

    rng = np.random.default_rng(3)
    root = rng.normal(size=(6, 6))
    estimate = BallEstimate(1.0, rng.normal(size=3), rng.normal(size=3), root @ root.T,
                            TrackState.TRACKING)
    expected = Odometry()
    expected.header.stamp.sec, expected.header.stamp.nanosec = 12, 345
    expected.header.frame_id, expected.child_frame_id = "world", "ball"
    p, v = expected.pose.pose.position, expected.twist.twist.linear
    p.x, p.y, p.z = estimate.position.tolist()
    v.x, v.y, v.z = estimate.velocity.tolist()
    expected.pose.pose.orientation.w = 1.0
    pose, twist = np.zeros((6, 6)), np.zeros((6, 6))
    pose[:3, :3], twist[:3, :3] = estimate.covariance[:3, :3], estimate.covariance[3:, 3:]
    pose[3:, 3:] = twist[3:, 3:] = UNKNOWN_ROTATION_VARIANCE * np.eye(3)
    expected.pose.covariance, expected.twist.covariance = pose.reshape(36), twist.reshape(36)
    floats = odometry_floats(estimate)
    assert floats is not None
    data = OdometryCdr("world", "ball").encode(12_000_000_345, *floats)
    assert deserialize_message(data, Odometry) == expected  # rclpy's padding is uninitialised
    for field in ("position", "velocity", "covariance"):
        broken = getattr(estimate, field).copy()
        broken.flat[-1] = np.nan
        damaged = BallEstimate(**{**estimate.__dict__, field: broken})
        assert odometry_floats(damaged) is None, field
