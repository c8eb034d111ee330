"""The two-juggle's coupled return map (juggler_control.two_ball_map) against the simulation.

The closed-form map (modified laws) agrees with the map measured on the exact simulation to
1e-9; the closed-form Jacobian at the fixed point (both laws) agrees with finite differences of
the simulated map to 1e-9; its spectrum is the one-ball horizontal blocks' and the roots of the
phase polynomial P; Jury's test on P is the region where those roots are inside the unit
circle; outside it the phase runs away, inside it converges.
"""

from __future__ import annotations

import numpy as np
import pytest
from juggler_bringup.systems import planar, spatial
from juggler_core.params import resolve

from juggler_control import two_ball_map as tbm

RUNNERS = {"planar": planar.BALLS[2], "spatial": spatial.BALLS[2]}


def setup(name: str, law: str, **overrides):
    runner = RUNNERS[name]
    values = resolve(runner.PARAMS, overrides)
    controller = runner.SYSTEM.make_controller(values, law)
    return controller, runner.simulated_map(values, controller)


@pytest.mark.parametrize("name, overrides", [
    ("planar", {}), ("planar", {"phase_target": 0.35, "phase_gain": 0.35}),
    ("spatial", {}), ("spatial", {"phase_target": 0.65, "ball_apex_azimuth": (0.2, 1.0)}),
])
def test_the_closed_form_coupled_map_is_the_simulated_one(name, overrides):
    controller, simulated = setup(name, "modified", **overrides)
    point = tbm.fixed_point(controller)
    rng = np.random.default_rng(21)
    n = (len(point) - 1) // 2
    scale = np.r_[np.full(2 * n, 0.02), 0.05 * controller.config.period]
    for _ in range(4):
        state = point + rng.uniform(-1.0, 1.0, len(point)) * scale  # unseen, not tiny
        closed = tbm.coupled_map(controller, state)["state"]
        measured = simulated(state)
        assert np.all(np.isfinite(closed)) and np.all(np.isfinite(measured))
        assert np.max(np.abs(closed - measured) / np.maximum(1.0, np.abs(measured))) < 1e-9
        assert np.max(np.abs(measured - state)) > 1e-4  # it moved: not a trivial agreement


@pytest.mark.parametrize("name", RUNNERS)
@pytest.mark.parametrize("law", ["original", "modified"])
def test_the_closed_form_jacobian_is_the_simulated_maps(name, law):
    controller, simulated = setup(name, law, phase_target=0.45, phase_gain=0.3)
    point = tbm.fixed_point(controller)
    np.testing.assert_allclose(simulated(point), point, rtol=0, atol=1e-12)  # a fixed point
    analytic = tbm.jacobian_at_fixed_point(controller)
    measured = tbm.finite_difference_jacobian(simulated, point)
    assert np.max(np.abs(analytic - measured)) < 1e-9
    # the phase really couples: the last row (the apex delay) depends on both balls' heights
    n = (len(point) - 1) // 2
    vertical = tbm.ball_maps(controller)[0].vertical
    assert abs(measured[-1, vertical]) > 0.01 and abs(measured[-1, n + vertical]) > 0.01


@pytest.mark.parametrize("name", RUNNERS)
def test_the_spectrum_is_the_horizontal_blocks_and_the_phase_polynomial(name):
    controller, _ = setup(name, "original", phase_gain=0.5, kappa1=0.05)
    jacobian = tbm.jacobian_at_fixed_point(controller)
    vertical, rho = tbm.phase_coefficients(controller)
    expected = list(np.roots(tbm.phase_polynomial(vertical, rho)))
    for ball in tbm.ball_maps(controller):
        keep = [i for i in range(len(ball.fixed_point)) if i != ball.vertical]
        expected += list(np.linalg.eigvals(ball.jacobian[np.ix_(keep, keep)]))
    # the characteristic polynomials (the two balls' identical blocks make double eigenvalues,
    # which eigvals resolves only to ~1e-8)
    np.testing.assert_allclose(np.poly(jacobian), np.real(np.poly(np.array(expected))),
                               rtol=0, atol=1e-9)


def test_jurys_test_is_where_the_roots_are_inside_the_unit_circle():
    rng = np.random.default_rng(3)
    vertical = rng.uniform(-1.2, 1.2, 4000)
    rho = rng.uniform(-1.5, 1.5, 4000)
    radius = tbm.phase_spectral_radius(vertical, rho)
    clear = np.abs(radius - 1.0) > 1e-6
    stable = tbm.phase_stable(vertical, rho)
    assert np.array_equal(stable[clear], radius[clear] < 1.0)
    assert 0.1 < stable.mean() < 0.9  # both sides sampled


@pytest.mark.parametrize("gain, converges", [(0.2, True), (0.6, True), (1.3, False),
                                             (-0.05, False)])
def test_the_phase_converges_inside_the_region_and_runs_away_outside(gain, converges):
    controller, _ = setup("planar", "modified", phase_gain=gain, phase_error_limit=0.5)
    vertical, rho = tbm.phase_coefficients(controller)
    assert bool(tbm.phase_stable(vertical, rho)) == converges
    point = tbm.fixed_point(controller)
    state = point.copy()
    state[-1] += 0.01 * controller.config.period  # 1 % of the period off
    errors = []
    for _ in range(80):
        state = tbm.coupled_map(controller, state)["state"]
        if not np.all(np.isfinite(state)):
            break
        errors.append(abs(state[-1] - point[-1]) / controller.config.period)
    if converges:
        assert len(errors) == 80 and errors[-1] < 1e-8
    else:
        assert len(errors) < 80 or errors[-1] > 0.02
