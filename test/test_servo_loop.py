"""The per-tick parts (controller tick, reference input) and the in-process servo loop.

The mirror-law node runs :class:`ControllerTick` one tick at a time and sim_node runs
:class:`ReferenceInput` one tick at a time; the in-process runners run the same parts a batch
of ticks at once. These tests check each part's rules, and that the batches are the ticks:
the same estimate sequence through the in-process loop and through the nodes' per-tick code
(the estimates as the CDR the node decodes) gives the same references to 1e-12.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from juggler_bringup.systems import line, spatial
from juggler_control.tick import NO_ESTIMATE, NOT_FINITE, ControllerTick, TickSettings
from juggler_core.params import resolve
from juggler_core.ros.cdr import odometry_cdr, odometry_state
from juggler_sim.reference_input import ReferenceInput

from juggler_bringup import servo_loop
from juggler_core import registry

PERIOD_NS = 1_000_000


def settings(**overrides) -> TickSettings:
    base = dict(period_s=1e-3, estimate_timeout_ns=250_000_000, joint_state_timeout_ns=0,
                safe_step=1e-3, max_ball_distance=20.0, max_ball_speed=50.0)
    return TickSettings(**{**base, **overrides})


def spatial_controller(law: str = "original"):
    return spatial.make_controller(resolve(spatial.PARAMS), law)


def test_a_tick_is_the_law_on_the_estimate_flown_to_the_deadline():
    controller = spatial_controller()
    tick = ControllerTick(controller, settings())
    p, v = np.array([0.52, 0.03, 0.9]), np.array([0.05, -0.02, 1.1])
    assert not tick.engaged
    assert tick.estimate(1_000_000_000, p, v, 1_002_000_000)
    position, velocity = tick.tick(1_007_000_000)
    flown_p = p + v * 0.007 - np.array([0.0, 0.0, 0.5 * 9.81 * 0.007**2])
    flown_v = v - np.array([0.0, 0.0, 9.81 * 0.007])
    expected = controller.reference(flown_p, flown_v)
    np.testing.assert_allclose(position, expected.position, rtol=0, atol=1e-13)
    np.testing.assert_allclose(velocity, expected.velocity, rtol=0, atol=1e-12)
    assert tick.state.tracking and tick.state.reason == ""


def test_a_stale_estimate_ramps_to_the_safe_pose_and_a_fresh_one_resumes():
    controller = spatial_controller()
    tick = ControllerTick(controller, settings(safe_step=0.002))
    tick.estimate(0, np.array([0.5, 0.2, 0.9]), np.zeros(3), 0)
    start, _ = tick.tick(PERIOD_NS)
    start = start.copy()
    safe = controller.safe_pose().position
    positions = [tick.tick(250_000_000 + k * PERIOD_NS)[0].copy() for k in range(1, 2000)]
    assert not tick.state.tracking and tick.state.reason == NO_ESTIMATE
    assert tick.state.safe_entries == 1
    steps = np.abs(np.diff(np.vstack([start, positions]), axis=0))
    assert steps.max() <= 0.002 + 1e-15  # never faster than safe_speed
    np.testing.assert_allclose(positions[-1], safe, atol=1e-12)
    tick.estimate(3_000_000_000, np.array([0.5, 0.0, 0.9]), np.zeros(3), 3_000_000_000)
    tick.tick(3_001_000_000)
    assert tick.state.tracking


@pytest.mark.parametrize("position, velocity", [
    ((math.nan, 0.0, 0.8), (0.0, 0.0, 0.0)),
    ((0.5, 0.0, 0.8), (0.0, math.inf, 0.0)),
    ((1000.0, 0.0, 0.8), (0.0, 0.0, 0.0)),  # 1 km away
    ((0.5, 0.0, 0.8), (0.0, 0.0, 80.0)),  # faster than max_ball_speed
])
def test_absurd_estimates_are_refused_and_are_no_estimate(position, velocity):
    tick = ControllerTick(spatial_controller(), settings())
    assert not tick.estimate(0, np.array(position), np.array(velocity), 0)
    assert tick.estimates_refused == 1 and not tick.engaged
    tick.estimate(0, np.array([0.5, 0.0, 0.8]), np.zeros(3), 0)
    for k in range(300):  # a stream of refused estimates: the watchdog times out
        tick.estimate(k * PERIOD_NS, np.array(position), np.array(velocity), k * PERIOD_NS)
        out = tick.tick(k * PERIOD_NS)
        assert np.all(np.isfinite(out[0])) and np.all(np.isfinite(out[1]))
    assert tick.estimates_refused == 301 and tick.state.reason == NO_ESTIMATE


def test_a_reference_is_clipped_into_the_limits_and_never_non_finite():
    controller = spatial_controller()
    tick = ControllerTick(controller, settings())
    lower, upper = controller.joint_limits
    tick.estimate(0, np.array([0.05, 0.0, 0.31]), np.array([0.0, 0.0, -3.0]), 0)  # at the shoulder
    position, velocity = tick.tick(0)
    assert np.all(position >= lower) and np.all(position <= upper)

    class Broken:  # a law that gives NaN (a division by zero at a singular point)
        name, joint_names, joint_limits, gravity = "broken", ("j",), (np.zeros(1), np.ones(1)), 9.81

        def reference(self, p, v):
            return controller.safe_pose()._replace(position=np.array([math.nan]))

        def safe_pose(self):
            return controller.safe_pose()._replace(position=np.array([0.5]))

    broken = ControllerTick(Broken(), settings())
    broken.estimate(0, np.array([0.5, 0.0, 0.8]), np.zeros(3), 0)
    position, velocity = broken.tick(0)
    assert np.all(np.isfinite(position)) and np.all(np.isfinite(velocity))
    assert broken.state.reason == NOT_FINITE
    assert broken.state.non_finite_ticks == 1


def test_the_reference_input_holds_extrapolates_and_filters_the_feed_forward():
    reference = ReferenceInput(np.array([-1.0]), np.array([1.0]), 50_000_000)
    held = reference.at(0, np.array([0.3]))
    assert reference.holding and held.position[0] == 0.3 and held.velocity[0] == 0.0
    for k in range(1, 6):  # a parabola: acceleration 2
        t = k * 1e-3
        reference.update(k * PERIOD_NS, np.array([t * t]), np.array([2.0 * t]))
    assert reference.at(5 * PERIOD_NS, np.zeros(1)).acceleration[0] == pytest.approx(2.0)
    reference.update(6 * PERIOD_NS, np.array([0.0]), np.array([5.0]))  # a jump (an impact)
    assert reference.state.acceleration[0] == pytest.approx(2.0)  # the median ignores it
    early = reference.at(5 * PERIOD_NS, np.zeros(1))  # stamped a period ahead
    assert early.position[0] == pytest.approx(-5.0e-3 + 0.5 * 2.0 * 1e-6)
    assert not reference.update(7 * PERIOD_NS, np.array([math.nan]), np.array([0.0]))
    assert not reference.update(7 * PERIOD_NS, np.array([1.5]), np.array([0.0]))  # off-limits
    assert reference.refused == 2
    hold = reference.at(80 * PERIOD_NS, np.array([0.25]))  # references stopped: hold
    assert reference.holding and hold.position[0] == 0.25


def test_a_batch_of_reference_input_ticks_is_the_ticks():
    rng = np.random.default_rng(3)
    count = 40
    now = (100 + np.arange(count)) * PERIOD_NS
    positions = np.cumsum(rng.normal(0, 1e-3, (count, 3)), axis=0)
    velocities = rng.normal(0, 1.0, (count, 3))
    single = ReferenceInput(-np.ones(3), np.ones(3), 50_000_000)
    batch = ReferenceInput(-np.ones(3), np.ones(3), 50_000_000)
    for stamp in (10 * PERIOD_NS, 99 * PERIOD_NS):  # some history
        for part in (single, batch):
            part.update(stamp, np.zeros(3), np.ones(3))
    plan = batch.plan(now, positions, velocities, np.zeros(3))
    for i in range(count):
        single.update(int(now[i]), positions[i], velocities[i])
        applied = single.at(int(now[i]), np.zeros(3))
        for got, want in zip(plan.reference, applied, strict=True):
            np.testing.assert_allclose(got[i], want, rtol=0, atol=1e-12)
    batch.commit(plan, 25, now)
    single_at_25 = ReferenceInput(-np.ones(3), np.ones(3), 50_000_000)
    for stamp in (10 * PERIOD_NS, 99 * PERIOD_NS):
        single_at_25.update(stamp, np.zeros(3), np.ones(3))
    for i in range(25):
        single_at_25.update(int(now[i]), positions[i], velocities[i])
    np.testing.assert_allclose(batch.state.acceleration, single_at_25.state.acceleration,
                               atol=1e-12)


class _Recorder:
    """Wraps a loop's parts to record what the batches computed and how much was kept."""

    def __init__(self, loop: servo_loop.Loop) -> None:
        self.rows: list[tuple] = []
        tick, inputs = loop.tick, loop.reference_input
        plan, commit = tick.plan, tick.commit
        input_plan = inputs.plan

        def recorded_plan(now, stamps, positions, velocities):
            result = plan(now, stamps, positions, velocities)
            self._pending = [now, stamps, positions, velocities, result, None]
            return result

        def recorded_input_plan(now, positions, velocities, measured):
            result = input_plan(now, positions, velocities, measured)
            self._pending[5] = result
            return result

        def recorded_commit(tick_plan, count, stamps, positions, velocities):
            now, stamps_, p, v, result, inputs_plan = self._pending
            for i in range(count):
                self.rows.append((int(now[i]), int(stamps_[i]), p[i].copy(), v[i].copy(),
                                  result.position[i].copy(), result.velocity[i].copy(),
                                  inputs_plan.reference.acceleration[i].copy()))
            commit(tick_plan, count, stamps, positions, velocities)

        tick.plan, tick.commit, inputs.plan = recorded_plan, recorded_commit, recorded_input_plan


@pytest.mark.parametrize("module, overrides", [
    (spatial, {"observation_rate": 60.0, "position_noise": 0.003, "velocity_noise": 0.03}),
    (line, {}),
])
def test_the_in_process_loop_makes_the_references_the_nodes_make(module, overrides):
    values = resolve(module.PARAMS, overrides)
    loop = servo_loop.Loop.build(module.SYSTEM, values, module.LAWS[0], seed=4)
    recorder = _Recorder(loop)
    impacts = []
    while len(impacts) < 4 and not loop.world.dropped:
        impacts.extend(loop.step(servo_loop.MAX_BATCH))
    assert len(impacts) >= 4 and len(recorder.rows) > 1000
    # The same estimates through the nodes' per-tick code: the mirror-law node decodes each
    # new estimate from its Odometry CDR (world x, y, z) and ticks; sim_node's reference input
    # takes each reference and applies it at its tick.
    system = module.SYSTEM
    controller = loop.controller
    tick = ControllerTick(controller, loop.tick.settings)
    inputs = ReferenceInput(*controller.joint_limits, loop.reference_input.timeout_ns)
    axes = np.asarray(system.axes)
    last_stamp = None
    for now, stamp, p, v, position, velocity, acceleration in recorder.rows:
        if stamp != last_stamp:
            world_p, world_v = np.zeros(3), np.zeros(3)
            world_p[axes], world_v[axes] = p, v
            decoded = odometry_state(odometry_cdr(stamp, "world", "ball", world_p, world_v,
                                                  np.zeros(36), np.zeros(36)))
            tick.estimate(decoded[0], decoded[1][axes], decoded[2][axes], stamp)
            last_stamp = stamp
        got_p, got_v = tick.tick(now)
        np.testing.assert_allclose(got_p, position, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got_v, velocity, rtol=0, atol=1e-12)
        inputs.update(now, got_p, got_v)
        applied = inputs.at(now, np.zeros(len(system.joint_names)))
        np.testing.assert_allclose(applied.acceleration, acceleration, rtol=0, atol=1e-9)


def test_the_registry_validates_a_value_the_same_way_for_the_command_line_and_the_node():
    """One validation: the in-process table and the node's table give the same refusal."""
    system = registry.SPATIAL
    for overrides in ({"kappa1": 5.0, "initial_position": (0.5, 0.0, 2.0)},
                      {"apex_radius": 0.95}, {"initial_position": (0.0, 0.0, 0.9)}):
        reasons = []
        for table in (spatial.PARAMS, system.law_params()):
            values = resolve(table, overrides)
            with pytest.raises(Exception) as refused:
                system.make_controller(values, "original")
            reasons.append(str(refused.value))
        assert reasons[0] == reasons[1], reasons
