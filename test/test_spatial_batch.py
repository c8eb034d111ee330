"""The vectorised spatial return maps against the single-run simulation (issue 14)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from juggler_bringup.systems import spatial
from juggler_core.params import resolve

from juggler_control import spatial_batch as sb
from juggler_control import spatial_return_map as rm

VALUES = resolve(spatial.PARAMS, {})
TURNED = {**VALUES, "apex_azimuth": 2.0, "apex_radius": 0.6, "apex_height": 1.0}
LIMITS = sb.Limits(VALUES["min_apex_height"], VALUES["workspace_height"])


def random_starts(config, count, seed, scale=(0.1, 0.1, 0.15, 0.3, 0.3)):
    rng = np.random.default_rng(seed)
    return rm.fixed_point(config) + rng.uniform(-1, 1, size=(count, 5)) * scale


def apex_velocity(states):
    return np.column_stack([states[:, 3:], np.zeros(len(states))])


def relative(a, b):
    return np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-3))


@pytest.mark.parametrize("values", [VALUES, TURNED])
def test_closed_form_batch_is_the_simulated_map(values):
    controller = spatial.make_controller(values, "modified")
    starts = random_starts(controller.config, 12, 3)
    simulated = spatial.simulated_return_map(values, controller)
    expected = np.array([simulated(s) for s in starts])
    step = sb.closed_form_step(controller.config, starts, limits=LIMITS)
    assert np.all(step.status == sb.STATUS_OK)
    assert relative(step.apex, expected) < 1e-9


@pytest.mark.parametrize("law", spatial.LAWS)
@pytest.mark.parametrize("values", [VALUES, TURNED])
def test_numerical_batch_is_the_simulated_map(law, values):
    controller = spatial.make_controller(values, law)
    starts = random_starts(controller.config, 10, 4)
    simulated = spatial.simulated_return_map(values, controller)
    expected = np.array([simulated(s) for s in starts])
    step = sb.numerical_step(controller.config, law, starts[:, :3], apex_velocity(starts),
                             limits=LIMITS)
    assert np.all(step.status == sb.STATUS_OK)
    assert relative(step.apex, expected) < 1e-9


@pytest.mark.parametrize("law", spatial.LAWS)
def test_many_impacts_are_the_simulated_run(law):
    controller = spatial.make_controller(VALUES, law)
    starts = random_starts(controller.config, 3, 5)
    impacts = 25
    run = sb.iterate(controller.config, law, starts, impacts, limits=LIMITS, kept=impacts)
    assert np.all(run.status == sb.STATUS_OK) and np.all(run.impacts == impacts)
    for i, state in enumerate(starts):
        result = spatial.simulate({**VALUES, "initial_position": tuple(state[:3]),
                                   "initial_velocity": (state[3], state[4], 0.0)},
                                  "ideal", law, impacts, None, 0)
        apexes = np.array([[*k.apex, k.velocity_out[0], k.velocity_out[1]]
                           for k in result.impacts])
        assert relative(run.tail[:, i], apexes) < 1e-9


def test_the_closed_form_and_the_numerical_batch_agree_over_many_impacts():
    config = spatial.make_controller(VALUES, "modified").config
    starts = random_starts(config, 200, 6)
    closed = sb.iterate(config, "modified", starts, 15, limits=LIMITS, kept=1)
    numeric = sb.iterate(config, "modified", starts, 15, limits=LIMITS, kept=1,
                         closed_form=False)
    assert np.array_equal(closed.status, numeric.status)
    ok = closed.status == sb.STATUS_OK
    assert ok.mean() > 0.9
    assert relative(closed.final[ok], numeric.final[ok]) < 1e-9


@pytest.mark.parametrize("law", spatial.LAWS)
def test_per_start_gains_are_per_start_configurations(law):
    config = spatial.make_controller(VALUES, law).config
    start = random_starts(config, 1, 7)[0]
    gains = np.array([0.02, 0.05, 0.09])
    together = sb.iterate(config, law, np.tile(start, (3, 1)), 12, gains={"kappa1": gains},
                          limits=LIMITS)
    for i, kappa1 in enumerate(gains):
        alone = sb.iterate(spatial.make_controller({**VALUES, "kappa1": kappa1}, law).config,
                           law, start[None], 12, limits=LIMITS)
        assert alone.status[0] == together.status[i] == sb.STATUS_OK
        np.testing.assert_allclose(together.final[i], alone.final[0], rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match="not gains"):
        sb.gains_for(config, 3, {"apex_height": 1.0})


@pytest.mark.parametrize("law", spatial.LAWS)
def test_losses_are_the_worlds(law):
    config = spatial.make_controller(VALUES, law).config
    target = config.target_apex
    cases = {  # a start and the world's reason for losing it
        "ball missed the paddle": np.array([target[0] + 0.45, target[1], target[2], 0, 0]),
        "apex below min_apex_height": np.array([target[0], target[1], 2.0, 0, 0]),
    }
    for reason, state in cases.items():
        result = spatial.simulate({**VALUES, "initial_position": tuple(state[:3]),
                                   "initial_velocity": (0.0, 0.0, 0.0)}, "ideal", law, 20,
                                  None, 0)
        words = re.sub(r"apex \S+ m below", "apex below", result.reason)
        assert result.dropped and words.startswith(reason), result.reason
        run = sb.iterate(config, law, state[None], 20, limits=LIMITS)
        assert sb.STATUS_NAMES[int(run.status[0])] == reason
        assert run.impacts[0] == len(result.impacts)


def test_a_start_the_world_refuses_is_refused():
    config = spatial.make_controller(VALUES, "modified").config
    # k(w0) = κ0 + κ1 γ (H* - H) > 1 far below the target with a big κ1
    low = np.array([[0.5, 0.0, 0.35, 0.0, 0.0]])
    run = sb.iterate(config, "modified", low, 5, gains={"kappa1": 5.0}, limits=LIMITS)
    assert run.status[0] == sb.STATUS_REFUSED and run.impacts[0] == 0


def test_settling_is_counted_in_impacts():
    config = spatial.make_controller(VALUES, "original").config
    fixed = rm.fixed_point(config)
    starts = np.array([fixed, fixed + np.array([0.05, 0.0, 0.0, 0.0, 0.0])])
    run = sb.iterate(config, "original", starts, 40, limits=LIMITS, target=fixed[:3],
                     tolerance=1e-3, kept=40)
    assert run.settled_after[0] == 0
    distance = np.linalg.norm(run.tail[:, 1, :3] - fixed[:3], axis=1)
    outside = np.flatnonzero(distance > 1e-3)
    assert run.settled_after[1] == outside[-1] + 1 > 0
    assert run.final_error[1] == pytest.approx(distance[-1])


def flights(law, count, seed):
    """Flights of ``law`` from the contacts of one step of random starts, and their spans."""
    config = spatial.make_controller(VALUES, law).config
    starts = random_starts(config, count, seed, scale=(0.05, 0.05, 0.05, 0.05, 0.05))
    step = sb.numerical_step(config, law, starts[:, :3], apex_velocity(starts), limits=LIMITS)
    ok = step.status == sb.STATUS_OK
    position, velocity = tuple(step.contact[ok].T), tuple(step.velocity_out[ok].T)
    f = sb._flight(config, law, position, velocity, sb.gains_for(config, int(ok.sum())))
    gravity = config.gravity
    floor = (velocity[2] + np.sqrt(velocity[2] ** 2 + 2 * gravity * position[2])) / gravity
    return config, f, floor


@pytest.mark.parametrize("law", spatial.LAWS)
def test_the_sampled_crossings_do_not_depend_on_the_block(law, monkeypatch):
    config, f, floor = flights(law, 60, 8)
    grid = np.linspace(0.0, 1.0, 50)
    whole = sb._sampled_crossings(law, config.gravity, f, floor, grid)
    monkeypatch.setattr(sb, "SAMPLE_BLOCK", 1)  # two samples a block: every seam is crossed
    pieces = sb._sampled_crossings(law, config.gravity, f, floor, grid)
    assert whole[0].mean() > 0.9
    for a, b in zip(whole, pieces, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("law", spatial.LAWS)
def test_the_impact_times_are_the_zeros_of_the_gap(law):
    from scipy.optimize import brentq

    config, f, floor = flights(law, 40, 9)
    grid = np.linspace(0.0, 1.0, 50)
    found, first, gap_low, gap_high = sb._sampled_crossings(law, config.gravity, f, floor, grid)
    rows = np.flatnonzero(found)
    low, high = floor[rows] * grid[first[rows]], floor[rows] * grid[first[rows] + 1]
    flights_found = f.take(rows)
    # from the secant point, and from a poor start at the bracket's end (bisection steps)
    for start_low, start_high in ((gap_low[rows], gap_high[rows]),
                                  (np.ones(len(rows)), np.full(len(rows), -1e-300))):
        times = sb._impact_times(law, config.gravity, flights_found, low, high, start_low,
                                 start_high)
        assert np.all((times >= low) & (times <= high))
        for i in range(len(rows)):
            one = flights_found.take(np.array([i]))

            def gap(t, one=one):
                return float(sb._impact_gap(law, config.gravity, one, np.array([t]))[0][0])

            expected = brentq(gap, low[i], high[i], xtol=1e-15, rtol=1e-15)
            assert abs(times[i] - expected) < 1e-13
