"""Spatial world: exact impacts on the paddle, misses, servo stepping, losses."""

from __future__ import annotations

import numpy as np
import pytest
from juggler_bringup.systems import spatial
from juggler_core.errors import ParameterError
from juggler_core.joints import JointReference
from juggler_core.params import resolve
from juggler_core.spatial_arm import paddle_coordinates, paddle_frame, paddle_point_velocity
from juggler_sim.spatial import SpatialWorld, SpatialWorldConfig

from juggler_core import ballistics

VALUES = resolve(spatial.PARAMS, {})


def world(tracking: str, ball, velocity, joints, rates=(0.0, 0.0, 0.0), **overrides):
    config = SpatialWorldConfig.from_params({**VALUES, **overrides}, tracking)
    return SpatialWorld(config, ball, velocity, joints, rates)


def test_impact_reflects_the_normal_velocity_relative_to_the_moving_paddle():
    # joints moving at constant rates (ideal tracking of a linear reference); the ball lands
    # off the roll axis, so all three joint rates move the contact point
    q0, rates = np.array([0.1, 0.05, 0.1]), np.array([0.5, 0.8, -1.5])
    w = world("ideal", [0.5, 0.09, 0.34], [0.2, -0.1, -3.0], q0, rates)
    alpha = w.config.restitution
    incoming = w.ball_velocity.copy()
    impacts = []
    for _ in range(100):
        q = w.servo.position
        impacts += w.step(JointReference(q + 0.0, rates, np.zeros(3)))
        if impacts:
            break
    assert len(impacts) == 1
    impact = impacts[0]
    elapsed = impact.time - (w.time - w.period)
    # the joints at the impact: the start of the last period plus its rates
    q_hit = w.servo.position - rates * (w.period - elapsed)
    b = np.array(impact.ball_position)
    _, across, gap = paddle_coordinates(b, q_hit, w.config.arm)
    assert abs(gap) < 1e-12 and abs(across) > 0.02
    before = incoming + ballistics.gravity_vector(9.81, 3) * impact.time
    normal = paddle_frame(q_hit, w.config.arm).normal
    surface = paddle_point_velocity(b, q_hit, rates, w.config.arm)
    out = np.array(impact.velocity_out)
    # normal: (ḃ⁺ - v)·n = -α (ḃ⁻ - v)·n; tangential velocity kept
    assert np.dot(out - surface, normal) == pytest.approx(-alpha * np.dot(before - surface, normal),
                                                          rel=1e-12)
    np.testing.assert_allclose(out - np.dot(out, normal) * normal,
                               before - np.dot(before, normal) * normal, atol=1e-12)
    apex, _ = ballistics.apex(b, out, 9.81)
    np.testing.assert_allclose(impact.apex, apex, atol=1e-12)


def test_a_ball_off_the_paddle_is_not_hit():
    w = world("servo", [0.95, 0.0, 0.6], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    hold = JointReference(np.zeros(3), np.zeros(3), np.zeros(3))
    for _ in range(400):
        assert not w.step(hold)
    assert w.dropped and "missed the paddle" in w.reason
    assert w.ball_position[2] < w.config.arm.shoulder_height  # it fell past the paddle


def test_step_is_one_period_and_none_holds_the_position():
    w = world("servo", [0.5, 0.0, 0.8], [0.0, 0.0, 0.0], [0.0, 0.1, 0.0])
    start = w.joint_state.position.copy()
    w.step(JointReference(np.array([0.3, 0.3, 0.3]), np.zeros(3), np.zeros(3)))
    assert w.time == pytest.approx(w.period, rel=1e-15)
    moved = w.joint_state.position.copy()
    assert np.all(moved != start)
    for _ in range(300):
        w.step(None)
    # held where the references stopped (servo settles there), velocity back to zero
    np.testing.assert_allclose(w.joint_state.position, moved, atol=1e-6)
    np.testing.assert_allclose(w.joint_state.velocity, 0.0, atol=1e-4)
    assert w.time == pytest.approx(301 * w.period, rel=1e-12)


@pytest.mark.parametrize("tight", [False, True])
def test_step_many_is_step_in_a_loop(tight):
    overrides = {"joint_torque_limit": (2.0, 2.0, 0.1), "joint_velocity_limit": (1.0, 1.0, 1.0)} \
        if tight else {}
    values = {**VALUES, **overrides, "initial_position": (0.6, 0.08, 0.8)}
    controller = spatial.make_controller(values, "original")
    fast, slow = (spatial.SYSTEM.make_world(values, "servo", controller.safe_pose().position)
                  for _ in range(2))
    saturated = False
    while fast.impact_count < 2 and not fast.dropped:
        p, v = ballistics.flight(fast.ball_position, fast.ball_velocity,
                                 fast.period * np.arange(64), 9.81)
        reference = controller.reference(p, v)
        count = fast.step_many(*reference)
        for i in range(count):
            slow.step(JointReference(*(r[i] for r in reference)))
        np.testing.assert_allclose(fast.servo.position, slow.servo.position, atol=1e-11)
        np.testing.assert_allclose(fast.ball_velocity, slow.ball_velocity, atol=1e-11)
        assert fast.time == pytest.approx(slow.time, abs=1e-12)
        assert fast.impact_count == slow.impact_count
        saturated |= slow.servo.saturated
    assert fast.impact_count >= 1
    assert saturated == tight


def test_losses_are_reported_with_their_reason():
    # the mirror law puts the shoulder at -k ε_b < 0 while the ball is above it
    limited = spatial.simulate({**VALUES, "joint_lower_limit": (-6.3, -0.03, -0.8)}, "servo",
                               "original", 20, None, 0)
    assert limited.dropped and "robot hit a limit (shoulder)" in limited.reason
    low = spatial.simulate({**VALUES, "min_apex_height": 0.85}, "ideal", "modified", 5, None, 0)
    assert low.dropped and "below min_apex_height" in low.reason
    assert len(low.impacts) == 1


def test_a_ball_starting_under_the_paddle_is_refused():
    with pytest.raises(ParameterError, match="initial_position"):
        world("servo", [0.5, 0.0, 0.2], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])


def test_paddle_pose_follows_the_joints():
    w = world("ideal", [0.5, 0.0, 0.8], [0.0, 0.0, 0.0], [np.pi / 2, 0.0, 0.0])
    pose = w.paddle_pose()
    middle = 0.5 * (w.config.arm.paddle_inner_radius + w.config.arm.paddle_outer_radius)
    np.testing.assert_allclose(pose.position, [0.0, middle, w.config.arm.shoulder_height],
                               atol=1e-12)
    np.testing.assert_allclose(pose.rotation[:, 2], [0.0, 0.0, 1.0], atol=1e-12)
