"""The two-juggle's per-tick parts and worlds: batches are the ticks, for two balls too.

The multi-ball controller tick (juggler_control.multi_ball_tick) one tick at a time (what a
mirror-law node juggling two balls runs, one estimate per ball) and a batch at a time (what the
in-process loop runs) give the same references (1e-12); the in-process two-ball loop's
references are the ones the nodes' per-tick code makes from the same estimates (decoded from
their Odometry CDR); the watchdog sends the arm to its safe pose when either ball's estimate is
stale; the multi-ball worlds' batched advance is their period-by-period step, and a ball that
is never hit does not change the other's juggle.
"""

from __future__ import annotations

import numpy as np
import pytest
from juggler_bringup.systems import planar, spatial
from juggler_control.multi_ball_tick import MultiBallTick
from juggler_control.tick import NO_ESTIMATE, NO_ESTIMATE_YET, TickSettings
from juggler_core.params import resolve
from juggler_core.ros.cdr import odometry_cdr, odometry_state
from juggler_sim.reference_input import ReferenceInput

from juggler_bringup import multi_ball_loop
from juggler_core import ballistics, registry
from juggler_sim import multi_ball
from juggler_sim import planar as planar_world

RUNNERS = {"planar": planar.BALLS[2], "spatial": spatial.BALLS[2]}
PERIOD_NS = 1_000_000


def settings(**overrides) -> TickSettings:
    base = dict(period_s=1e-3, estimate_timeout_ns=250_000_000, joint_state_timeout_ns=0,
                safe_step=1e-3, max_ball_distance=20.0, max_ball_speed=50.0)
    return TickSettings(**{**base, **overrides})


def controller(name: str, law: str = "modified", **overrides):
    runner = RUNNERS[name]
    return runner.SYSTEM.make_controller(resolve(runner.PARAMS, overrides), law)


@pytest.mark.parametrize("name", RUNNERS)
def test_a_batch_of_two_ball_ticks_is_the_ticks(name):
    two = controller(name)
    runner = RUNNERS[name]
    values = resolve(runner.PARAMS)
    start_p, start_v = runner.SYSTEM.start_state(values)
    d = two.dimension
    count = 300
    now = (1000 + np.arange(count, dtype=np.int64)) * PERIOD_NS
    # each ball's frames at its own rate and phase (60 Hz and 45 Hz), noisy
    rng = np.random.default_rng(2)
    stamps = np.stack([now - (now % (16_000_000)) - 3_000_000,
                       now - (now % (22_000_000)) - 7_000_000], axis=1)
    positions = np.stack([start_p[:d], start_p[d:]])[np.newaxis] \
        + rng.normal(0.0, 0.003, (count, 2, d)) * (stamps[..., np.newaxis] % 5)
    velocities = np.stack([start_v[:d], start_v[d:]])[np.newaxis] + rng.normal(0.0, 0.03,
                                                                              (count, 2, d))
    for row in range(1, count):  # an estimate keeps its value until its stamp changes
        for ball in (0, 1):
            if stamps[row, ball] == stamps[row - 1, ball]:
                positions[row, ball] = positions[row - 1, ball]
                velocities[row, ball] = velocities[row - 1, ball]
    batch = MultiBallTick(two, settings())
    single = MultiBallTick(two, settings())
    for part in (batch, single):  # the same history before the batch
        for ball in (0, 1):
            part.estimate(ball, int(stamps[0, ball]), positions[0, ball], velocities[0, ball], 0)
        part.tick(int(now[0]) - PERIOD_NS)
    plan = batch.plan(now, stamps, positions, velocities)
    blended = 0
    for i in range(count):
        for ball in (0, 1):
            if stamps[i, ball] != single.estimate_stamps_ns[ball]:
                single.estimate(ball, int(stamps[i, ball]), positions[i, ball],
                                velocities[i, ball], int(stamps[i, ball]))
        position, velocity = single.tick(int(now[i]))
        np.testing.assert_allclose(plan.position[i], position, rtol=0, atol=1e-12)
        np.testing.assert_allclose(plan.velocity[i], velocity, rtol=0, atol=1e-12)
        assert plan.states[i].tracking
    batch.commit(plan, count, stamps, positions, velocities)
    assert batch.estimate_stamps_ns == single.estimate_stamps_ns
    np.testing.assert_allclose(batch.state.position, single.state.position, atol=1e-12)
    flown = np.concatenate([positions[-1, 0], positions[-1, 1]])
    blended += 0.0 < two.attention_on_second(flown, np.concatenate(
        [velocities[-1, 0], velocities[-1, 1]])) < 1.0
    assert len({tuple(r) for r in np.round(plan.position, 9)}) > 100  # the reference moved


def test_the_watchdog_sends_the_arm_to_its_safe_pose_when_either_ball_is_unseen():
    two = controller("spatial")
    tick = MultiBallTick(two, settings(safe_step=0.002))
    ball_0, ball_1 = np.array([0.48, -0.12, 0.9]), np.array([0.48, 0.12, 0.7])
    assert tick.estimate(0, 0, ball_0, np.zeros(3), 0)
    tick.tick(PERIOD_NS)
    assert not tick.state.tracking and tick.state.reason == NO_ESTIMATE_YET  # ball 1 unseen
    assert tick.estimate(1, 0, ball_1, np.zeros(3), 0)
    tick.tick(2 * PERIOD_NS)
    assert tick.state.tracking
    for k in range(3, 400):  # ball 0 keeps being seen, ball 1 is not any more
        tick.estimate(0, k * PERIOD_NS, ball_0, np.zeros(3), k * PERIOD_NS)
        tick.tick(k * PERIOD_NS)
    assert not tick.state.tracking and tick.state.reason == NO_ESTIMATE
    assert not tick.estimate(1, 400 * PERIOD_NS, np.array([np.nan, 0.0, 1.0]), np.zeros(3), 0)
    assert tick.estimates_refused == 1
    tick.estimate(1, 400 * PERIOD_NS, ball_1, np.zeros(3), 400 * PERIOD_NS)
    tick.estimate(0, 400 * PERIOD_NS, ball_0, np.zeros(3), 400 * PERIOD_NS)
    tick.tick(401 * PERIOD_NS)
    assert tick.state.tracking and tick.state.safe_entries == 1


class _Recorder:
    """Wraps a two-ball loop's tick to record what the batches computed and kept."""

    def __init__(self, loop: multi_ball_loop.MultiBallLoop) -> None:
        self.rows: list[tuple] = []
        tick, inputs = loop.tick, loop.reference_input
        plan, commit, input_plan = tick.plan, tick.commit, inputs.plan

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
                self.rows.append((int(now[i]), stamps_[i].copy(), p[i].copy(), v[i].copy(),
                                  result.position[i].copy(), result.velocity[i].copy(),
                                  inputs_plan.reference.acceleration[i].copy()))
            commit(tick_plan, count, stamps, positions, velocities)

        tick.plan, tick.commit, inputs.plan = recorded_plan, recorded_commit, recorded_input_plan


@pytest.mark.parametrize("name, overrides", [
    ("spatial", {"observation_rate": 60.0, "position_noise": 0.003, "velocity_noise": 0.03}),
    ("planar", {}),
])
def test_the_two_ball_loop_makes_the_references_the_nodes_make(name, overrides):
    runner = RUNNERS[name]
    values = resolve(runner.PARAMS, overrides)
    loop = multi_ball_loop.MultiBallLoop.build(runner.SYSTEM, values, "original", seed=4)
    recorder = _Recorder(loop)
    impacts = []
    while len(impacts) < 6 and not loop.world.dropped:
        impacts.extend(loop.step(1024))
    assert {i.ball_index for i in impacts} == {0, 1} and len(recorder.rows) > 1000
    # the same estimates through a node's per-tick code: each ball's estimate decoded from its
    # Odometry CDR (world x, y, z) when new, then a tick; the arm's reference input per tick
    system = runner.SYSTEM
    tick = MultiBallTick(loop.controller, loop.tick.settings)
    inputs = ReferenceInput(*loop.controller.joint_limits, loop.reference_input.timeout_ns)
    axes = np.asarray(system.axes)
    last = [None, None]
    for now, stamps, p, v, position, velocity, acceleration in recorder.rows:
        for ball in (0, 1):
            if stamps[ball] != last[ball]:
                world_p, world_v = np.zeros(3), np.zeros(3)
                world_p[axes], world_v[axes] = p[ball], v[ball]
                decoded = odometry_state(odometry_cdr(int(stamps[ball]), "world",
                                                      f"ball_{ball}", world_p, world_v,
                                                      np.zeros(36), np.zeros(36)))
                tick.estimate(ball, decoded[0], decoded[1][axes], decoded[2][axes],
                              int(stamps[ball]))
                last[ball] = stamps[ball]
        got_p, got_v = tick.tick(now)
        np.testing.assert_allclose(got_p, position, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got_v, velocity, rtol=0, atol=1e-12)
        inputs.update(now, got_p, got_v)
        applied = inputs.at(now, np.zeros(len(system.joint_names)))
        np.testing.assert_allclose(applied.acceleration, acceleration, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", RUNNERS)
def test_the_worlds_batched_advance_is_their_period_steps(name):
    runner = RUNNERS[name]
    values = resolve(runner.PARAMS)
    two = runner.SYSTEM.make_controller(values, "modified")
    fast, slow = (runner.SYSTEM.make_world(values, "servo", two.safe_pose().position)
                  for _ in range(2))
    hits = 0
    # (the slow world runs open loop on the fast one's references: keep it to a few impacts)
    while hits < 5:
        count = fast.horizon(400)
        # the law on the balls' free flight over the batch (what the ticks would see)
        times = fast.period * np.arange(count)
        flown = [ballistics.flight(fast.ball_positions[i], fast.ball_velocities[i], times,
                                   two.gravity) for i in (0, 1)]
        reference = two.reference(np.concatenate([flown[0][0], flown[1][0]], axis=-1),
                                  np.concatenate([flown[0][1], flown[1][1]], axis=-1))
        advanced, impacts = fast.advance(*reference)
        for i in range(advanced):
            slow.step(type(reference)(*(r[i] for r in reference)))
        np.testing.assert_allclose(fast.servo.position, slow.servo.position, atol=1e-11)
        np.testing.assert_allclose(fast.ball_position, slow.ball_position, atol=1e-11)
        assert fast.time == pytest.approx(slow.time, abs=1e-9)  # sums of periods, rounded
        assert [i.ball_index for i in impacts] == [i.ball_index for i in slow.impacts]
        hits += len(impacts)
        assert not fast.dropped, fast.reason
    assert hits >= 4


def test_a_ball_that_is_never_hit_does_not_change_the_other_ones_juggle():
    values = resolve(planar.PARAMS)
    one_ball = registry.PLANAR
    law = one_ball.make_controller(values, "modified")
    config = one_ball.world_config(values, "servo")
    alone = planar_world.PlanarWorld(config, (0.45, 0.6), (0.0, 0.0))
    together = multi_ball.MultiBallPlanarWorld(config, [(0.45, 0.6), (0.5, 30.0)],
                                               [(0.0, 0.0), (0.0, 5.0)])
    for _ in range(3000):
        reference = law.reference(alone.ball_position, alone.ball_velocity)
        first = alone.step(reference)
        second = together.step(reference)
        assert [(i.time, i.apex) for i in first] == [(i.time, i.apex) for i in second]
        assert all(i.ball_index == 0 for i in second)
        np.testing.assert_array_equal(together.ball_positions[0], alone.ball_position)
    assert len(alone.impacts) >= 3 and not together.dropped
