"""The two-juggle's mirror law (juggler_control.two_ball_law) and its registry entries.

The attention is exactly on one ball around each impact and continuous through the impacts;
the reference's rate and acceleration are its derivatives along the flight of both balls; one
state and a batch give the same reference; the phase term moves each ball's gain by ±κ_φ e;
bad two-ball parameters are refused naming the parameter.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from juggler_bringup.systems import planar, spatial
from juggler_control.two_ball_law import TwoBallMirrorLaw
from juggler_core.elementwise import SCALAR
from juggler_core.errors import ParameterError
from juggler_core.params import resolve

from juggler_core import ballistics, registry

RUNNERS = {"planar": planar.BALLS[2], "spatial": spatial.BALLS[2]}
CASES = [(name, law) for name in RUNNERS for law in ("original", "modified")]


def controller(name: str, law: str, **overrides) -> TwoBallMirrorLaw:
    runner = RUNNERS[name]
    return runner.SYSTEM.make_controller(resolve(runner.PARAMS, overrides), law)


def flight_of_both(law: TwoBallMirrorLaw, positions, velocities, times):
    """The stacked states of both balls flying free from (positions, velocities) (2, d)."""
    flown = [ballistics.flight(positions[i], velocities[i], times, law.gravity) for i in (0, 1)]
    return (np.concatenate([flown[0][0], flown[1][0]], axis=-1),
            np.concatenate([flown[0][1], flown[1][1]], axis=-1))


def at_fixed_point(law: TwoBallMirrorLaw, phase: float, time: float):
    """Both balls on their fixed orbits, ball 0 hit at t = 0 and ball 1 at phase × T; the
    stacked state at ``time`` ∈ (0, phase T) (between the two impacts) and just before t = 0."""
    c = law.config
    d = law.dimension
    targets = [np.array(ball.config.target_apex) if d == 3 else
               np.array([ball.config.apex_x, ball.config.apex_height]) for ball in law.laws]
    half = c.period / 2.0
    # apex of ball 0 at +T/2 (it was hit at 0), apex of ball 1 at phase T - T/2
    states = []
    for target, apex_time in ((targets[0], half), (targets[1], phase * c.period - half)):
        states.append(ballistics.flight(target, np.zeros(d), time - apex_time, law.gravity))
    return (np.concatenate([states[0][0], states[1][0]]),
            np.concatenate([states[0][1], states[1][1]]))


@pytest.mark.parametrize("name, law", CASES)
@pytest.mark.parametrize("phase", [0.35, 0.5, 0.65])
def test_the_attention_is_on_one_ball_at_each_impact_and_moves_between(name, law, phase):
    two = controller(name, law, phase_target=phase)
    period = two.config.period
    # just after ball 0's impact, through the interval, just before ball 1's
    times = np.linspace(1e-6, phase * period - 1e-6, 301)
    sigma = []
    for t in times:
        p, v = at_fixed_point(two, phase, float(t))
        sigma.append(two.attention_on_second(p, v))
    sigma = np.array(sigma)
    blend = two.config
    fraction = times / (phase * period)
    assert np.all(sigma[fraction < blend.blend_start - 1e-3] == 0.0)
    assert np.all(sigma[fraction > blend.blend_end + 1e-3] == 1.0)
    assert np.all(np.diff(sigma) >= -1e-12)  # it only moves towards ball 1 (to round-off)
    assert np.max(np.abs(np.diff(sigma))) < 0.02  # no jump
    # and through ball 1's impact: its velocity reflected, the attention still 1
    p, v = at_fixed_point(two, phase, phase * period)
    d = two.dimension
    after = v.copy()
    after[2 * d - 1] = -v[2 * d - 1]
    assert two.attention_on_second(p, v) == 1.0 and two.attention_on_second(p, after) == 1.0


@pytest.mark.parametrize("name, law", CASES)
def test_the_reference_rate_and_acceleration_are_its_derivatives_along_the_flight(name, law):
    two = controller(name, law)
    rng = np.random.default_rng(5)
    period = two.config.period
    checked = 0
    for _ in range(40):
        t = float(rng.uniform(0.05, 0.45)) * period
        p, v = at_fixed_point(two, 0.5, t)
        p = p + rng.normal(0.0, 0.01, p.shape)
        v = v + rng.normal(0.0, 0.05, v.shape)
        d = two.dimension
        step = 1e-5
        positions, velocities = p.reshape(2, d), v.reshape(2, d)
        flown_p, flown_v = flight_of_both(two, positions, velocities,
                                          np.array([-2 * step, -step, 0.0, step, 2 * step]))
        refs = two.reference(flown_p, flown_v)
        now = two.reference(p, v)
        rate = (refs.position[3] - refs.position[1]) / (2 * step)
        accel = (refs.velocity[3] - refs.velocity[1]) / (2 * step)
        np.testing.assert_allclose(now.velocity, rate, atol=2e-6 * (1 + np.abs(rate).max()))
        np.testing.assert_allclose(now.acceleration, accel, atol=1e-4 * (1 + np.abs(accel).max()))
        checked += 0.0 < two.attention_on_second(p, v) < 1.0
    assert checked >= 10  # many samples inside the blend, where its own derivatives count


@pytest.mark.parametrize("name, law", CASES)
def test_one_state_and_a_batch_give_the_same_reference(name, law):
    two = controller(name, law)
    rng = np.random.default_rng(1)
    samples = [at_fixed_point(two, 0.5, float(rng.uniform(0.0, 1.0)) * two.config.period)
               for _ in range(60)]
    positions = np.array([p for p, _ in samples]) + rng.normal(0.0, 0.02, (60, 2 * two.dimension))
    velocities = np.array([v for _, v in samples])
    batch = two.reference(positions, velocities)
    for i in range(60):
        one = two.reference(positions[i], velocities[i])
        for got, want in zip(batch, one, strict=True):
            np.testing.assert_allclose(got[i], want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", RUNNERS)
def test_the_phase_term_moves_each_gain_by_the_phase_error(name):
    two = controller(name, "modified", phase_gain=0.3, phase_target=0.5)
    c = two.config
    p, v = at_fixed_point(two, 0.62, 0.3 * c.period)  # ball 1 late by 0.12 periods
    assert float(two.phase(p, v)) == pytest.approx(0.62, abs=1e-12)
    d = two.dimension
    one_ball = [law.gain(p[i * d:(i + 1) * d], v[i * d:(i + 1) * d]) for i, law in
                enumerate(two.laws)]
    gains = two.gain(p, v)
    assert gains[0] - one_ball[0] == pytest.approx(0.3 * 0.12, abs=1e-12)  # ball 0 harder
    assert gains[1] - one_ball[1] == pytest.approx(-0.3 * 0.12, abs=1e-12)  # ball 1 softer
    # saturated beyond phase_error_limit, and wrapped around the circle
    assert float(two.phase_error(SCALAR, 0.5 + 0.4)) == pytest.approx(c.phase_error_limit)
    assert float(two.phase_error(SCALAR, 0.02)) == pytest.approx(-c.phase_error_limit)
    assert float(two.phase_error(SCALAR, 0.45)) == pytest.approx(-0.05)


@pytest.mark.parametrize("name", RUNNERS)
def test_the_phase_estimate_is_constant_in_flight(name):
    two = controller(name, "original")
    p, v = at_fixed_point(two, 0.41, 0.05)
    d = two.dimension
    flown_p, flown_v = flight_of_both(two, p.reshape(2, d), v.reshape(2, d),
                                      np.linspace(0.0, 0.3 * two.config.period, 50))
    phases = two.phase(flown_p, flown_v)
    np.testing.assert_allclose(phases, 0.41, atol=1e-12)


def test_the_registry_offers_two_balls_for_the_planar_and_spatial_systems():
    for name in ("planar", "spatial"):
        two = registry.get(name, 2)
        assert two.name == name and two.balls == 2
        assert two.joint_names == registry.get(name).joint_names
        assert registry.get(name, 1) is registry.SYSTEMS[name]
    with pytest.raises(ParameterError, match="balls"):
        registry.get("line", 2)
    with pytest.raises(ParameterError, match="balls"):
        registry.get("planar", 3)


@pytest.mark.parametrize("overrides, name", [
    ({"blend_start": 0.6, "blend_end": 0.5}, "blend_end"),
    ({"phase_target": 0.99}, "phase_target"),
    ({"phase_error_limit": 0.0}, "phase_error_limit"),
    ({"ball_apex_x": (0.3, 0.9)}, "apex_x"),  # beyond the bar
    ({"second_position": (0.55, -0.1)}, "second_position"),
    ({"initial_phase": 0.5, "second_position": (0.55, 0.5)}, "initial_phase"),  # on the bar
])
def test_bad_two_ball_parameters_are_refused_naming_them(overrides, name):
    runner = RUNNERS["planar"]
    with pytest.raises(ParameterError) as refused:
        runner.SYSTEM.validate(resolve(runner.PARAMS, overrides), "modified")
    assert refused.value.name == name


def test_the_start_places_ball_1_on_the_flight_through_its_apex():
    runner = RUNNERS["spatial"]
    values = resolve(runner.PARAMS, {"initial_phase": 0.3})
    positions, velocities = runner.SYSTEM.start_state(values)
    apex = np.array(values["second_position"])
    height = apex[2] - values["shoulder_height"]
    delay = 0.3 * 2.0 * math.sqrt(2.0 * height / values["gravity"])
    # ball 1 flies up to its apex in `delay` seconds
    reached, rate = ballistics.flight(positions[3:], velocities[3:], delay, values["gravity"])
    np.testing.assert_allclose(reached, apex, atol=1e-12)
    np.testing.assert_allclose(rate, 0.0, atol=1e-12)
    np.testing.assert_allclose(positions[:3], values["initial_position"])
