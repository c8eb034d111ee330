"""Flight map (3), collision map (4) and the exact crossing solver."""

from __future__ import annotations

import numpy as np
import pytest
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec, parse_assignments, resolve

from juggler_core import ballistics

GRAVITY = 9.81


def test_flight_is_a_group_and_keeps_energy():
    rng = np.random.default_rng(1)
    position = rng.normal(size=(100, 3))
    velocity = rng.normal(size=(100, 3))
    t1, t2 = rng.uniform(0, 2, size=(2, 100))
    p1, v1 = ballistics.flight(position, velocity, t1, GRAVITY)
    p2, v2 = ballistics.flight(p1, v1, t2, GRAVITY)
    p3, v3 = ballistics.flight(position, velocity, t1 + t2, GRAVITY)
    np.testing.assert_allclose(p2, p3, atol=1e-12)
    np.testing.assert_allclose(v2, v3, atol=1e-12)
    energy0 = ballistics.scaled_energy(position[:, 2], velocity[:, 2], GRAVITY)
    energy1 = ballistics.scaled_energy(p3[:, 2], v3[:, 2], GRAVITY)
    np.testing.assert_allclose(energy0, energy1, rtol=1e-12, atol=1e-12)


def test_apex_has_zero_vertical_velocity_and_the_right_height():
    position, velocity = ballistics.apex([0.1, 0.5], [0.2, 3.0], GRAVITY)
    assert velocity[1] == pytest.approx(0.0, abs=1e-15)
    assert position[1] == pytest.approx(0.5 + 9.0 / (2 * GRAVITY))
    assert position[0] == pytest.approx(0.1 + 0.2 * 3.0 / GRAVITY)


def test_collision_map_on_the_line_is_equation_4():
    restitution = 0.7
    ball, robot = -3.0, 0.5
    out = ballistics.collide([ball], [robot], [1.0], restitution)
    assert out[0] == pytest.approx(-restitution * ball + (1 + restitution) * robot)


def test_collision_keeps_tangential_velocity():
    normal = np.array([0.0, np.sin(0.3), np.cos(0.3)])
    ball = np.array([0.4, -0.2, -2.0])
    out = ballistics.collide(ball, np.zeros(3), normal, 1.0)
    tangent = ball - ball.dot(normal) * normal
    np.testing.assert_allclose(out - out.dot(normal) * normal, tangent, atol=1e-15)
    assert out.dot(normal) == pytest.approx(-ball.dot(normal))


@pytest.mark.parametrize("g0, g1, g2", [(1.0, -3.0, 2.0), (1e-9, -5.0, -9.81), (2.0, 1.0, -9.81)])
def test_crossing_times_are_roots(g0, g1, g2):
    for t in ballistics.ball_surface_crossing_times(g0, g1, g2):
        assert g0 + g1 * t + 0.5 * g2 * t * t == pytest.approx(0.0, abs=1e-12)


def test_params_resolve_and_refuse_with_the_name():
    specs = (
        ParamSpec("restitution", "float", 0.8, "α", minimum=0.0, maximum=1.0),
        ParamSpec("initial_position", "vector", (0.0, 0.0, 1.0), "start", unit="m", length=3),
    )
    values = resolve(specs, parse_assignments(["initial_position=0.1,0,0.5"]))
    assert values == {"restitution": 0.8, "initial_position": (0.1, 0.0, 0.5)}
    with pytest.raises(ParameterError, match="restitution"):
        resolve(specs, {"restitution": "1.5"})
    with pytest.raises(ParameterError, match="not a number"):
        resolve(specs, {"restitution": "abc"})
    with pytest.raises(ParameterError, match="unknown parameter"):
        resolve(specs, {"restitutoin": "0.5"})
    with pytest.raises(ParameterError, match="3 comma-separated"):
        resolve(specs, {"initial_position": "1,2"})
