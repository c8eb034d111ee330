"""The line world: exact flight and impacts, both tracking modes, drops, and the return map."""

from __future__ import annotations

import numpy as np
import pytest
from juggler_bringup.systems import line as line_system
from juggler_core.params import resolve

from juggler_bringup import servo_loop
from juggler_control import line_law
from juggler_core import ballistics
from juggler_sim import line as line_world


def values(**overrides):
    return resolve(line_system.PARAMS, overrides)


def run(tracking, impacts=60, duration=None, **overrides):
    outcome, _ = line_system.run(values(**overrides), tracking, impacts, duration)
    return outcome


def apexes(outcome) -> np.ndarray:
    return np.array([impact.apex[-1] for impact in outcome.impacts])


def law_config(**overrides) -> line_law.LineConfig:
    return line_law.LineConfig.from_params(values(**overrides))


@pytest.mark.parametrize("tracking", ["ideal", "servo"])
def test_flights_are_ballistic_between_impacts(tracking):
    outcome = run(tracking, impacts=25, kappa1=0.04)
    gravity = 9.81
    for before, after in zip(outcome.impacts, outcome.impacts[1:], strict=False):
        elapsed = after.time - before.time
        height, rate = ballistics.flight(before.ball_position, before.velocity_out, elapsed,
                                         gravity)
        assert height[0] == pytest.approx(after.ball_position[0], abs=1e-9)
        # The apex record is the top of that flight, energy kept on the way.
        assert before.apex[0] == pytest.approx(
            float(ballistics.apex_height(height[0], rate[0], gravity)), rel=1e-12)
        assert rate[0] < 0 < after.velocity_out[0]


def test_ideal_impacts_are_on_the_mirror_plane_and_obey_the_restitution_law():
    config = law_config(kappa1=0.03)
    outcome = run("ideal", impacts=30, kappa1=0.03)
    previous_out = 0.0
    for index, impact in enumerate(outcome.impacts):
        assert abs(impact.ball_position[0]) < 1e-12
        speed_in = np.sqrt(previous_out**2 + (2 * 9.81 * 0.5 if index == 0 else 0.0))
        gain = float(config.gain(0.0, -speed_in))
        # (4) with (6): ḃ⁺ = -α ḃ⁻ + (1 + α)(-k ḃ⁻)
        expected = (0.7 + 1.7 * gain) * speed_in
        assert impact.velocity_out[0] == pytest.approx(expected, rel=1e-9)
        previous_out = impact.velocity_out[0]


@pytest.mark.timeout(120)
def test_energy_does_not_drift_over_1e5_impacts():
    # α = 1 and κ0 = κ1 = 0: the robot rests at the plane, every bounce is elastic.
    elastic = run("ideal", impacts=100_000, restitution=1.0, kappa1=0.0, initial_height=0.8)
    assert not elastic.dropped and len(elastic.impacts) == 100_000
    np.testing.assert_allclose(apexes(elastic), 0.8, rtol=1e-9)
    # The juggle itself: at the fixed point the apex must not wander either.
    juggle = run("ideal", impacts=100_000, kappa1=0.02, initial_height=1.0)
    assert np.max(np.abs(apexes(juggle) - 1.0)) < 1e-9


def test_servo_world_keeps_flight_energy_between_impacts():
    config = line_world.LineWorldConfig.from_params(values())
    world = line_world.LineWorld(config, robot_position=-0.3)
    hold = line_law.LineMirrorLaw(law_config()).safe_pose()
    energy0 = ballistics.scaled_energy(world.ball_position, world.ball_velocity, 9.81)
    for _ in range(300):  # 0.3 s of fall, well above the robot
        assert world.step(hold) == []
    energy1 = ballistics.scaled_energy(world.ball_position, world.ball_velocity, 9.81)
    assert energy1[0] == pytest.approx(energy0[0], rel=1e-12)
    assert world.time == pytest.approx(0.3, abs=1e-12)


def test_servo_impact_is_found_exactly_inside_a_period():
    config = line_world.LineWorldConfig.from_params(values(initial_height=0.4))
    world = line_world.LineWorld(config)
    hold = line_law.LineMirrorLaw(law_config(initial_height=0.4)).safe_pose()
    while not world.impacts:
        world.step(hold)
    impact = world.impacts[0]
    # The robot holds at 0 against gravity: the fall takes sqrt(2 h / γ).
    assert impact.time == pytest.approx(np.sqrt(2 * 0.4 / 9.81), abs=1e-9)
    assert impact.ball_position[0] == pytest.approx(0.0, abs=1e-9)
    assert impact.velocity_out[0] == pytest.approx(0.7 * np.sqrt(2 * 9.81 * 0.4), rel=1e-7)


@pytest.mark.parametrize("kappa1", [0.0005, 0.001, 0.0025])
@pytest.mark.parametrize("initial_height", [0.3, 0.9, 1.4])
def test_simulated_return_map_is_the_analytic_map_in_ideal_mode(kappa1, initial_height):
    config = law_config(kappa1=kappa1, initial_height=initial_height)
    outcome = run("ideal", impacts=40, kappa1=kappa1, initial_height=initial_height)
    measured = np.concatenate([[initial_height], apexes(outcome)])
    np.testing.assert_allclose(measured[1:], line_law.apex_map(config, measured[:-1]),
                               rtol=1e-9)


@pytest.mark.parametrize("kappa1", [0.01, 0.03, 0.05])
def test_ideal_tracking_converges_to_the_target_apex(kappa1):
    outcome = run("ideal", impacts=300, kappa1=kappa1)
    assert not outcome.dropped
    assert apexes(outcome)[-1] == pytest.approx(1.0, rel=1e-9)


# Servo tolerance: the apex within 0.1 % of the target after 40 impacts, with a servo slow
# and weak enough that the impact transient is visible.
SERVO_TOLERANCE = 1e-3


@pytest.mark.parametrize("kappa1, servo", [
    (0.02, {}),
    (0.04, {"servo_bandwidth": 20.0, "force_limit": 15.0}),
    (0.02, {"servo_rate": 250.0, "servo_bandwidth": 40.0, "force_limit": 20.0}),
])
def test_servo_tracking_converges_to_the_target_apex(kappa1, servo):
    outcome = run("servo", impacts=40, kappa1=kappa1, **servo)
    assert not outcome.dropped, outcome.reason
    assert apexes(outcome)[-5:] == pytest.approx(np.ones(5), rel=SERVO_TOLERANCE)


def test_period_one_before_the_threshold_and_period_two_just_past_it():
    config = law_config()
    threshold = line_law.period_doubling_threshold(config)
    before = apexes(run("ideal", impacts=3000, kappa1=0.95 * threshold))
    assert np.ptp(before[-50:]) < 1e-9
    after = apexes(run("ideal", impacts=3000, kappa1=1.05 * threshold))
    tail = after[-50:]
    assert np.ptp(tail) > 0.05  # two distinct apexes ...
    np.testing.assert_allclose(tail[2:], tail[:-2], rtol=1e-9)  # ... alternating
    assert np.all((tail[1:] - 1.0) * (tail[:-1] - 1.0) < 0)  # one above, one below the target


def test_the_ball_is_lost_far_past_the_threshold():
    config = law_config()
    outcome = run("ideal", impacts=2000, kappa1=1.2 * line_law.loss_threshold(config))
    assert outcome.dropped
    assert outcome.reason in ("driven down", "apex below min_apex_height", "robot hit a limit")


@pytest.mark.parametrize("tracking", ["ideal", "servo"])
@pytest.mark.parametrize("overrides, reason", [
    ({"restitution": 0.0, "kappa0": 0.0, "kappa1": 0.0}, "came to rest on the robot"),
    ({"restitution": 0.5, "kappa0": 0.0, "kappa1": 0.0}, "apex below min_apex_height"),
    ({"kappa0": 0.5, "kappa1": 0.0, "initial_height": 1.0, "workspace_height": 3.0},
     "left the workspace"),
    ({"robot_lower_limit": -0.15}, "robot hit a limit"),
])
def test_drop_reasons(tracking, overrides, reason):
    outcome = run(tracking, impacts=200, **overrides)
    assert outcome.dropped
    assert outcome.reason == reason


@pytest.mark.timeout(60)
def test_a_cascade_of_small_bounces_ends():
    outcome = run("ideal", impacts=10**7, restitution=0.99, kappa0=0.0, kappa1=0.0,
                  min_apex_height=1e-12)
    assert outcome.dropped
    assert len(outcome.impacts) < 10**5


def test_duration_bounds_a_run():
    for tracking in ("ideal", "servo"):
        outcome = run(tracking, impacts=None, duration=3.0)
        assert not outcome.dropped
        assert outcome.duration == pytest.approx(3.0, abs=1e-3)
        assert all(impact.time <= 3.0 for impact in outcome.impacts)


def test_servo_and_ideal_agree_with_a_stiff_servo():
    ideal = run("ideal", impacts=15, kappa1=0.03)
    servo = run("servo", impacts=15, kappa1=0.03)
    np.testing.assert_allclose(apexes(servo), apexes(ideal), rtol=1e-6)


@pytest.mark.parametrize("servo", [{}, {"servo_bandwidth": 20.0, "force_limit": 15.0}])
def test_coasting_is_the_same_as_stepping_every_period(servo):
    resolved = values(kappa1=0.04, **servo)
    loop = servo_loop.Loop.build(line_system.SYSTEM, resolved, "original", 0)
    stepped = []
    while len(stepped) < 12 and not loop.world.dropped:
        stepped.extend(loop.step(1))  # one servo period at a time: no batch, no coasting
    coasted, _ = servo_loop.run(line_system.SYSTEM, resolved, "original", 12, None, 0)
    assert len(coasted.impacts) == len(stepped) == 12
    # The feed-forward is a median of velocity differences (as sim_node makes it), whose
    # round-off (~1e-12 relative) coasting smooths out: it follows the parabola through the
    # first reference of each stretch.
    np.testing.assert_allclose([i.apex[0] for i in coasted.impacts],
                               [i.apex[0] for i in stepped], rtol=1e-9)
    np.testing.assert_allclose([i.time for i in coasted.impacts],
                               [i.time for i in stepped], atol=1e-9)


def test_coast_refuses_when_the_servo_would_saturate():
    law_cfg, world_cfg = line_system.configs(values(force_limit=12.0))
    world = line_world.LineWorld(world_cfg, robot_position=-0.5)  # far off the reference
    reference = line_law.LineMirrorLaw(law_cfg).reference(world.ball_position,
                                                          world.ball_velocity)
    assert world.coast(reference, 50) == 0
    assert world.time == 0.0
