"""The simulated rig's exposure clock, trigger messages and renderer shortcuts (no ROS graph)."""

from __future__ import annotations

import numpy as np
import pytest
from juggler_core.ballistics import flight
from juggler_core.ros import cdr
from juggler_sim.cameras import CameraRigConfig, StereoRig
from rclpy.serialization import serialize_message

from juggler_sim import cameras, exposure

PERIOD_NS = 1_000_000


def test_every_exposure_is_due_once_in_the_period_that_holds_it() -> None:
    clock = exposure.ExposureClock(60.0, 0.0025)
    start = 7_000_000_000
    found = [(now, clock.due(now, PERIOD_NS)) for now in range(start, start + 10**9, PERIOD_NS)]
    exposures = [(now, t) for now, t in found if t is not None]
    instants = np.array([t for _now, t in exposures])
    assert len(instants) == 60
    np.testing.assert_array_equal(instants, start + 2_500_000 + clock.frame_ns * np.arange(60))
    assert all(now <= t < now + PERIOD_NS for now, t in exposures)
    assert clock.skipped == 0


def test_exposures_slept_through_are_skipped_and_counted() -> None:
    clock = exposure.ExposureClock(100.0, 0.0)
    assert clock.due(0, PERIOD_NS) == 0
    # the servo sleeps 35 ms: exposures at 10, 20 and 30 ms can no longer be taken
    assert clock.due(35 * PERIOD_NS, PERIOD_NS) is None
    assert clock.skipped == 3
    assert clock.due(40 * PERIOD_NS, PERIOD_NS) == 40 * PERIOD_NS
    with pytest.raises(ValueError):
        exposure.ExposureClock(0.0, 0.0)


def _stamp(message) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


def _ball(message) -> np.ndarray:
    """A ball trigger's centre as the camera node reads it (its CDR bytes)."""
    return np.array(cdr.read_point_stamped(serialize_message(message))[1])


def test_trigger_messages_round_trip() -> None:
    ball = np.array([0.41, -0.02, 0.83])
    paddle = np.array([[0.3, -0.1, 0.5], [0.6, -0.1, 0.5], [0.6, 0.1, 0.52], [0.3, 0.1, 0.52]])
    point = exposure.ball_message(12_345_678_901, ball)
    polygon = exposure.paddle_message(12_345_678_901, paddle)
    assert _stamp(point) == _stamp(polygon) == 12_345_678_901
    assert point.header.frame_id == polygon.header.frame_id == "world"
    np.testing.assert_array_equal(_ball(point), ball)
    stamp, vertices = cdr.read_polygon_stamped(serialize_message(polygon), 64)
    assert stamp == 12_345_678_901
    np.testing.assert_allclose(exposure.paddle_outline(vertices), paddle, atol=1e-7)  # float32
    polygon.polygon.points = polygon.polygon.points[:2]
    _, vertices = cdr.read_polygon_stamped(serialize_message(polygon), 64)
    assert exposure.paddle_outline(vertices) is None


def test_the_paddle_overlap_shortcut_never_skips_an_occluding_paddle() -> None:
    """Whenever the shortcut says the paddle's image misses the ball's patch, the exact
    per-pixel ray test finds no occluded pixel there (so images are unchanged by it); and it
    does let the ray test run when the paddle hides the ball."""
    rig = StereoRig(CameraRigConfig(), seed=0)
    rng = np.random.default_rng(5)
    skipped = hidden = 0
    for _ in range(400):
        ball = np.array([0.45, 0.0, 0.55]) + rng.uniform(-0.3, 0.3, 3)
        centre = ball + rng.uniform(-0.25, 0.25, 3)
        u, v = rng.normal(size=3), rng.normal(size=3)
        u /= np.linalg.norm(u)
        v -= (v @ u) * u
        v /= np.linalg.norm(v)
        polygon = np.array([centre + 0.08 * (np.cos(a) * u + np.sin(a) * v)
                            for a in np.linspace(0, 2 * np.pi, 6, endpoint=False)])
        camera = rig.left
        pixel, _depth = camera.project(ball)
        half = 8
        r0, c0 = int(pixel[1]) - half, int(pixel[0]) - half
        patch = (r0, r0 + 2 * half, c0, c0 + 2 * half)
        rows = np.arange(patch[0], patch[1], dtype=float)[:, None]
        cols = np.arange(patch[2], patch[3], dtype=float)[None, :]
        distance = float(np.linalg.norm(ball - camera.position))
        occluded = cameras._paddle_occludes(camera, polygon, rows, cols, distance).any()
        if not cameras._may_overlap(camera, polygon, patch):
            skipped += 1
            assert not occluded
        hidden += bool(occluded)
    assert skipped > 100 and hidden > 10  # both branches exercised


def test_render_pair_drops_images_with_the_configured_probability() -> None:
    rig = StereoRig(CameraRigConfig(drop_probability=0.3), seed=3)
    pairs = [rig.render_pair(np.array([0.45, 0.0, 0.7])) for _ in range(400)]
    dropped = sum(image is None for pair in pairs for image in pair)
    assert 0.22 < dropped / 800 < 0.38
    again = StereoRig(CameraRigConfig(drop_probability=0.3), seed=3)
    first = again.render_pair(np.array([0.45, 0.0, 0.7]))
    for image, expected in zip(first, pairs[0], strict=True):  # seeded: reproducible
        assert (image is None and expected is None) or np.array_equal(image, expected)


class _Publisher:
    def __init__(self, sent: list, topic: str) -> None:
        self.sent, self.topic = sent, topic

    def publish(self, message) -> None:
        self.sent.append((self.topic, message))


class _Node:
    """What ExposureTrigger needs of a node: publishers, here into a list."""

    def __init__(self) -> None:
        self.sent: list = []

    def create_publisher(self, _type, topic: str, _qos):
        return _Publisher(self.sent, topic)


def test_triggers_sent_ahead_are_resent_only_when_the_world_disagrees() -> None:
    from juggler_sim.sim_parts import ExposureTrigger

    node = _Node()
    trigger = ExposureTrigger(node, {"frame_rate": 100.0, "exposure_offset": 0.0}, 9.81)
    corners = np.array([[0.3, -0.1, 0.0], [0.6, -0.1, 0.0], [0.6, 0.1, 0.0], [0.3, 0.1, 0.0]])
    asked = []

    def paddle():  # the sim's paddle, asked for only when a trigger goes out
        asked.append(1)
        return corners

    position, velocity = np.array([0.45, 0.0, 0.6]), np.array([0.0, 0.0, 2.0])
    for tick in range(60):  # free flight: the world follows the flight map exactly
        world_ns = tick * PERIOD_NS
        p, v = flight(position, velocity, world_ns * 1e-9, 9.81)
        trigger.tick(world_ns, PERIOD_NS, tuple(p), tuple(v), paddle)
    balls = [m for topic, m in node.sent if topic == exposure.TOPICS["ball"]]
    stamps = [_stamp(m) for m in balls]
    assert stamps == sorted(set(stamps)) and trigger.corrections == 0
    assert len(asked) == len(balls) < 60
    assert stamps[:6] == [0, 10_000_000, 20_000_000, 30_000_000, 40_000_000, 50_000_000]
    for message in balls:  # each is the flight at its instant
        expected, _ = flight(position, velocity, _stamp(message) * 1e-9, 9.81)
        np.testing.assert_allclose(_ball(message), expected, atol=1e-12)
    # an "impact" in the period after a trigger was sent ahead: it is resent, same stamp
    node.sent.clear()
    world_ns = 69 * PERIOD_NS  # the exposure at 70 ms is more than a period ahead: a prediction
    trigger.tick(world_ns, PERIOD_NS, (0.45, 0.0, 0.31), (0.0, 0.0, -3.0), paddle)
    trigger.tick(world_ns + PERIOD_NS, PERIOD_NS, (0.45, 0.0, 0.30), (0.0, 0.0, 3.0), paddle)
    balls = [m for topic, m in node.sent if topic == exposure.TOPICS["ball"]]
    assert [_stamp(m) for m in balls] == [70_000_000, 70_000_000]
    assert trigger.corrections == 1
    np.testing.assert_allclose(_ball(balls[0]),
                               flight((0.45, 0.0, 0.31), (0.0, 0.0, -3.0), 1e-3, 9.81)[0])
    np.testing.assert_allclose(_ball(balls[1]), (0.45, 0.0, 0.30))  # at its instant


def test_a_held_ball_is_triggered_where_it_is_and_never_resent() -> None:
    """Before its release the sim holds the ball: a trigger sent ahead must not predict a fall
    (the next tick would find the ball still there and resend every exposure of the hold, and
    the camera node would render each of them twice); at the release it is resent once."""
    from juggler_sim.sim_parts import ExposureTrigger

    node = _Node()
    trigger = ExposureTrigger(node, {"frame_rate": 100.0, "exposure_offset": 0.0}, 9.81)
    held = (0.45, 0.0, 0.6)
    for tick in range(60):
        trigger.tick(tick * PERIOD_NS, PERIOD_NS, held, (0.0, 0.0, 0.0), lambda: None, True)
    balls = [m for topic, m in node.sent if topic == exposure.TOPICS["ball"]]
    assert len(balls) == 7 and trigger.corrections == 0  # the exposures at 0, 10, ..., 60 ms
    for message in balls:
        np.testing.assert_allclose(_ball(message), held, atol=0.0)
    # let go in the period after a trigger was sent ahead: that one is resent from the flight
    node.sent.clear()
    trigger.tick(69 * PERIOD_NS, PERIOD_NS, held, (0.0, 0.0, 0.0), lambda: None, True)
    released, _ = flight(held, (0.0, 0.0, 0.0), 1e-3, 9.81)
    trigger.tick(70 * PERIOD_NS, PERIOD_NS, tuple(released), (0.0, 0.0, -9.81e-3), lambda: None,
                 False)
    balls = [m for topic, m in node.sent if topic == exposure.TOPICS["ball"]]
    assert [_stamp(m) for m in balls] == [70_000_000, 70_000_000]
    assert trigger.corrections == 1
    assert _ball(balls[1])[2] < held[2]
