"""The nodes' input checks without ROS: stamps from a far future, triggers and calibrations
that cannot be rendered or used.

The message fuzz test (test_hardening_messages.py) drives the same checks through a running
graph; these pin each rule down.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from juggler_bringup.systems import spatial
from juggler_control.tick import MAX_ESTIMATE_LEAD_NS, NO_ESTIMATE, ControllerTick, TickSettings
from juggler_core.camera_model import CameraInfoData
from juggler_core.params import resolve
from juggler_sim.reference_input import MAX_DIFFERENCE_GAP_NS, ReferenceInput

from juggler_sim import camera_node
from juggler_vision import vision_node

PERIOD_NS = 1_000_000
BALL = np.array([0.5, 0.0, 0.8])


def _tick() -> ControllerTick:
    controller = spatial.make_controller(resolve(spatial.PARAMS), "original")
    return ControllerTick(controller, TickSettings(
        period_s=1e-3, estimate_timeout_ns=250_000_000, joint_state_timeout_ns=0,
        safe_step=1e-3, max_ball_distance=20.0, max_ball_speed=50.0))


def test_an_estimate_for_a_far_future_is_refused_and_does_not_keep_the_watchdog_happy():
    tick = _tick()
    now = 10_000_000_000
    assert tick.estimate(now, BALL, np.zeros(3), now, now_ns=now)
    assert tick.estimate(now + MAX_ESTIMATE_LEAD_NS, BALL, np.zeros(3), now, now_ns=now)
    far = now + 3600 * 10**9
    assert not tick.estimate(far, BALL, np.zeros(3), now, now_ns=now)
    assert tick.estimates_refused == 1
    for k in range(1, 2000):  # only the refused one would have stayed fresh for an hour
        position, velocity = tick.tick(now + MAX_ESTIMATE_LEAD_NS + k * PERIOD_NS)
        assert np.all(np.isfinite(position)) and np.all(np.isfinite(velocity))
    assert tick.state.reason == NO_ESTIMATE


def test_a_reference_for_a_far_future_is_refused():
    reference = ReferenceInput(-np.ones(3), np.ones(3), 50_000_000)
    now = 5_000_000_000
    assert reference.update(now + PERIOD_NS, np.zeros(3), np.zeros(3), now_ns=now)  # early
    assert not reference.update(now + MAX_DIFFERENCE_GAP_NS + 1, np.zeros(3), np.zeros(3),
                                now_ns=now)
    assert not reference.update(now + 10**15, np.full(3, 0.5), np.full(3, 1.0), now_ns=now)
    assert reference.refused == 2
    applied = reference.at(now + 2 * PERIOD_NS, np.zeros(3))
    np.testing.assert_allclose(applied.position, 0.0, atol=1e-12)  # not extrapolated back


@pytest.mark.parametrize("points, ok", [
    ([[0.5, 0.0, 0.8]], True),
    ([[math.nan, 0.0, 0.8]], False),
    ([[0.5, math.inf, 0.8]], False),
    ([[1e6, 0.0, 0.8]], False),
    ([[0.4, 0.1, 0.3], [0.6, 0.1, 0.3], [0.6, -0.1, 0.3]], True),
])
def test_a_trigger_that_cannot_be_rendered_is_refused(points, ok):
    assert camera_node._in_scene(np.array(points)) is ok


def _info(**changes) -> CameraInfoData:
    base = dict(width=640, height=480, frame_id="left", k=(600.0, 0, 320, 0, 600, 240, 0, 0, 1),
                r=(1.0, 0, 0, 0, 1, 0, 0, 0, 1), p=(600.0, 0, 320, 0, 0, 600, 240, 0, 0, 0, 1, 0))
    return CameraInfoData(**{**base, **changes})


@pytest.mark.parametrize("changes, ok", [
    ({}, True),
    ({"width": 0}, False),
    ({"height": 10**6}, False),
    ({"p": (math.nan,) * 12}, False),
    ({"k": (math.inf,) + (0.0,) * 8}, False),
])
def test_a_camera_info_that_cannot_calibrate_is_refused(changes, ok):
    assert vision_node._usable_info(_info(**changes)) is ok


def test_a_non_finite_estimate_is_never_published():
    class Estimate:
        position = np.array([0.5, 0.0, 0.8])
        velocity = np.zeros(3)
        covariance = np.eye(6)

    assert vision_node.odometry_floats(Estimate()) is not None
    Estimate.covariance = np.full((6, 6), math.nan)
    assert vision_node.odometry_floats(Estimate()) is None
    Estimate.covariance, Estimate.velocity = np.eye(6), np.array([0.0, math.inf, 0.0])
    assert vision_node.odometry_floats(Estimate()) is None
