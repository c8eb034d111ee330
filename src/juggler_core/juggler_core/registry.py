"""The system registry: every juggler the project knows, and how its parts are made.

One entry per system (``line``, ``planar``, ``spatial``) says everything the rest of the
project needs to wire it: its mirror laws, joint names and world axes, its parameter tables,
the factories of its controller (``juggler_control``) and of its world (``juggler_sim``), and
the check of a start. The command line, the in-process runners, ``sim_node``,
``mirror_law_node``, the vision node and the launcher all read it; nothing else lists the
systems.

Parameter tables (``ParamSpec`` tuples, :mod:`juggler_core.params`):

- ``physics``: constants both the world and the law need (gravity, restitution, geometry);
- ``start``: where a ball starts (the sim node's release point, the in-process start);
- the law's own table (``LAW_PARAMS`` of the control module) and the world's own
  (``WORLD_PARAMS`` of the world module).

A node declares the tables it uses: ``mirror_law_node`` physics + law + start (the start,
for the same check of k(w₀) the command line makes), ``sim_node`` physics + world + start.
Each value is therefore validated by the same :class:`ParamSpec` and the same cross-checks
wherever it is set.

The control and world modules are imported only when their factories are asked for, so the
mirror-law node never imports ``juggler_sim`` (a real arm replaces it) and this module imports
neither. A control module provides ``LAW_PARAMS`` and ``controller_from_params(values, law)``;
a world module ``WORLD_PARAMS``, ``world_config(values, tracking)`` and ``make_world(config,
ball_position, ball_velocity, joint_position, joint_velocity)``.

Several balls (the two-juggle, docs/two_juggle.md): an entry lists its multi-ball forms as
:class:`Balls` variants; ``get(name, balls=2)`` (:meth:`System.with_balls`) is the same system
with the multi-ball law, world and start in place of the one-ball ones (states stacked, ball
0's components first), so every factory above works unchanged for it.
"""

from __future__ import annotations

import importlib
import importlib.util
import itertools
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from juggler_core import ballistics, physics
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec, check_choice
from juggler_core.planar_kinematics import (
    BAR_LENGTH,
    INCLINE,
    JOINT_LIMIT,
    SERVO_VELOCITY_LIMIT,
    incline_gravity,
)
from juggler_core.spatial_arm import ARM_PARAMS, JOINT_NAMES, SPATIAL_PHYSICS_PARAMS

FloatArray = np.ndarray
TRACKINGS = ("ideal", "servo")


def merge_tables(*tables: Iterable[ParamSpec]) -> tuple[ParamSpec, ...]:
    """One table from several; a name in two tables must be the same spec there.

    Raises:
        ValueError: a name declared differently twice (a programming error).
    """
    merged: dict[str, ParamSpec] = {}
    for spec in itertools.chain(*tables):
        if spec.name in merged and merged[spec.name] != spec:
            raise ValueError(f"parameter '{spec.name}' is declared differently twice")
        merged.setdefault(spec.name, spec)
    return tuple(merged.values())


def _module(path: str) -> Any:
    """Import ``path`` (``package.module``, or ``package.module:NAME`` for an object of that
    module with the same attributes); a clear error when its package is not installed (a real
    arm has no ``juggler_sim``), any other import error is a bug and propagates."""
    path, _, attribute = path.partition(":")
    package = path.split(".", 1)[0]
    if importlib.util.find_spec(package) is None:
        raise ParameterError("system", f"needs the package {package}, which is not installed")
    module = importlib.import_module(path)
    return getattr(module, attribute) if attribute else module


@dataclass(frozen=True)
class Balls:
    """How a system juggles several balls at once (docs/two_juggle.md): its multi-ball law and
    world factories (``module:NAME`` paths, see :func:`_module`) and its start.

    Attributes:
        count: the number of balls.
        control_module, world_module: the multi-ball law's and world's factories (the same
            attributes as a system's modules: ``LAW_PARAMS``, ``controller_from_params``;
            ``WORLD_PARAMS``, ``world_config``, ``make_world``).
        start: the start table (ball 0 as in the one-ball system, then the others).
        start_state: values -> (positions, velocities), the balls' states stacked, shape
            ``(count · d,)`` each (ball 0's components first).
    """

    count: int
    control_module: str
    world_module: str
    start: tuple[ParamSpec, ...]
    start_state: Callable[[Mapping[str, Any]], tuple[FloatArray, FloatArray]]
    start_check: Callable[[Mapping[str, Any]], None] = field(default=lambda values: None)


@dataclass(frozen=True)
class System:
    """One juggler: its laws, joints, axes, parameter tables and part factories.

    Attributes:
        name: as users spell it (``juggler sim NAME``, ``system:=NAME``).
        summary: one line for help texts.
        laws: the mirror laws it offers, the default first.
        joint_names: the robot's joints in order (``joint_states``, ``joint_references``).
        axes: which components of a world (x, y, z) vector the system's vectors use, the
            vertical last (line ``(2,)``, planar ``(0, 2)``, spatial ``(0, 1, 2)``).
        physics: constants the world and the law share.
        start: where a ball starts.
        control_module, world_module: dotted module paths of its law and its world.
        start_state: values -> (position, velocity) of the start, system coordinates.
        vertical_gravity: values -> γ, the ball's acceleration along the system's vertical
            [m/s²] (the planar incline's g·sin(incline)).
        start_check: values -> None, a system's own refusals of a start (ParameterError).
        balls: how many balls this entry juggles (1, or the count of :meth:`with_balls`).
        variants: the multi-ball forms it offers (:class:`Balls`).
    """

    name: str
    summary: str
    laws: tuple[str, ...]
    joint_names: tuple[str, ...]
    axes: tuple[int, ...]
    physics: tuple[ParamSpec, ...]
    start: tuple[ParamSpec, ...]
    control_module: str
    world_module: str
    start_state: Callable[[Mapping[str, Any]], tuple[FloatArray, FloatArray]]
    vertical_gravity: Callable[[Mapping[str, Any]], float]
    start_check: Callable[[Mapping[str, Any]], None] = field(default=lambda values: None)
    balls: int = 1
    variants: tuple[Balls, ...] = ()

    def with_balls(self, count: int) -> System:
        """The same system juggling ``count`` balls: its law, world and start replaced by the
        multi-ball ones (name, joints, axes and physics kept).

        Raises:
            ParameterError: ``balls``: the system offers no such count.
        """
        if count == self.balls:
            return self
        for variant in self.variants:
            if variant.count == count:
                return replace(self, balls=count, control_module=variant.control_module,
                               world_module=variant.world_module, start=variant.start,
                               start_state=variant.start_state,
                               start_check=variant.start_check, variants=())
        offered = ", ".join(str(n) for n in (1, *(v.count for v in self.variants)))
        raise ParameterError("balls", f"{count} is not offered by {self.name} (it juggles "
                             f"{offered})")

    # -- parameter tables -------------------------------------------------------------------
    def law_params(self) -> tuple[ParamSpec, ...]:
        """What the controller needs: physics, the law's table, the start."""
        return merge_tables(self.physics, _module(self.control_module).LAW_PARAMS, self.start)

    def world_params(self) -> tuple[ParamSpec, ...]:
        """What the world needs: physics, the world's table, the start."""
        return merge_tables(self.physics, _module(self.world_module).WORLD_PARAMS, self.start)

    def params(self, *extra: Iterable[ParamSpec]) -> tuple[ParamSpec, ...]:
        """The whole table (law and world), then ``extra`` tables (an in-process runner's)."""
        return merge_tables(self.law_params(), self.world_params(), *extra)

    # -- the parts --------------------------------------------------------------------------
    def check_law(self, law: str) -> str:
        check_choice("law", law, self.laws)
        return law

    def make_controller(self, values: Mapping[str, Any], law: str) -> Any:
        """The mirror-law controller for resolved values, its start checked.

        Raises:
            ParameterError: an unknown law, a bad law configuration, or a start that breaks
                the mirror law's assumption -1 < k(w₀) < 1.
        """
        controller = _module(self.control_module).controller_from_params(
            values, self.check_law(law))
        self.check_start(controller, values)
        return controller

    def check_start(self, controller: Any, values: Mapping[str, Any]) -> None:
        """Refuse a start where k(w₀) is outside (-1, 1): the paddle must stay below the
        ball and move slower than it (docs/conventions.md). Names ``kappa1``, the gain a
        user turns (``kappa0`` is refused by its own range)."""
        self.start_check(values)
        position, velocity = self.start_state(values)
        # one gain per ball (a multi-ball law gives each ball's)
        gains = np.atleast_1d(np.asarray(controller.gain(position, velocity), dtype=float))
        for index, gain in enumerate(gains.tolist()):
            if not -1.0 < gain < 1.0:
                ball = f" of ball {index}" if len(gains) > 1 else ""
                raise ParameterError(
                    "kappa1", f"the mirror gain{ball} at the start k(w0) = kappa0 + kappa1 "
                    f"(η* - η0) = {gain:.4g} is outside (-1, 1) (the robot must stay below the "
                    "ball and move slower than it)")

    def world_config(self, values: Mapping[str, Any], tracking: str) -> Any:
        """The world's frozen configuration, its start checked (ParameterError on bad
        values): the sim node validates a runtime change with it, so a start the command
        line refuses is refused there too."""
        check_choice("tracking", tracking, TRACKINGS)
        self.start_check(values)
        return _module(self.world_module).world_config(values, tracking)

    def world_factory(self) -> Any:
        """The world module (or multi-ball factory): ``world_config``, ``make_world(config,
        ball_position, ball_velocity, joint_position, joint_velocity)`` for any state."""
        return _module(self.world_module)

    def make_world(self, values: Mapping[str, Any], tracking: str,
                   joint_position: FloatArray | None = None,
                   joint_velocity: FloatArray | None = None) -> Any:
        """The world with a ball at the start and the robot at ``joint_position`` (default 0)."""
        position, velocity = self.start_state(values)
        module = _module(self.world_module)
        count = len(self.joint_names)
        joints = np.zeros(count) if joint_position is None else np.asarray(joint_position, float)
        rates = np.zeros(count) if joint_velocity is None else np.asarray(joint_velocity, float)
        return module.make_world(module.world_config(values, tracking), position, velocity,
                                 joints, rates)

    def validate(self, values: Mapping[str, Any], law: str, tracking: str = "servo") -> Any:
        """The one validation of a whole parameter set: controller, start and world.

        Returns the controller. Raises ParameterError naming the parameter.
        """
        controller = self.make_controller(values, law)
        self.world_config(values, tracking)
        return controller


def _line_start(values: Mapping[str, Any]) -> tuple[FloatArray, FloatArray]:
    return np.array([float(values["initial_height"])]), np.zeros(1)


def _vector_start(values: Mapping[str, Any]) -> tuple[FloatArray, FloatArray]:
    return (np.array(values["initial_position"], dtype=float),
            np.array(values["initial_velocity"], dtype=float))


def _above_floor(values: Mapping[str, Any]) -> None:
    """A ball starts above the floor (the vertical coordinate, last, positive): below it,
    the start is no juggle, whatever the law's gain there."""
    height = values["initial_position"][-1]
    if not height > 0.0:
        raise ParameterError("initial_position", f"the ball starts at height {height:g} m, "
                             "at or below the floor (it must be above 0)")


def _spatial_start_check(values: Mapping[str, Any]) -> None:
    _above_floor(values)
    position = values["initial_position"]
    if math.hypot(position[0], position[1]) < 1e-3:
        raise ParameterError("initial_position", "the ball starts on the base's axis, where "
                             "its azimuth is undefined")


def _vertical(values: Mapping[str, Any]) -> float:
    return float(values["gravity"])


def _shoulder(values: Mapping[str, Any]) -> float:
    return float(values["shoulder_height"])


def _incline(values: Mapping[str, Any]) -> float:
    return incline_gravity(float(values["gravity"]), float(values["incline"]))


#: How far a start may be from the robot's base [m]: farther is a typo, not a juggle.
START_REACH = 100.0


# --- the two-juggle's starts (docs/two_juggle.md) ---------------------------------------------

INITIAL_PHASE = ParamSpec(
    "initial_phase", "float", 0.25, "ball 1 passes second_position at t = initial_phase × its "
    "bounce period from there (wrapped into (-½, ½] periods): with both balls starting at rest "
    "at the same height, the relative phase of their first impacts", "", minimum=0.0,
    maximum=1.0)


def _second_ball(dimension: int, position: tuple[float, ...]) -> tuple[ParamSpec, ...]:
    axes = ("x", "z") if dimension == 2 else ("x", "y", "z")
    return (
        ParamSpec("second_position", "vector", position, "where ball 1 is at t = initial_phase "
                  f"× its period ({', '.join(axes)}); its first apex when second_velocity is "
                  "horizontal", "m", length=dimension, minimum=-START_REACH, maximum=START_REACH),
        ParamSpec("second_velocity", "vector", (0.0,) * dimension, "ball 1's velocity there "
                  f"({', '.join(axes)})", "m/s", length=dimension, minimum=-100.0, maximum=100.0),
        INITIAL_PHASE)


def _second_ball_delay(values: Mapping[str, Any], level: float, gravity: float) -> float:
    """When ball 1 passes second_position [s]: initial_phase × its bounce period from there
    (physics.bounce_period above ``level`` [m]), wrapped into (-½, ½] periods."""
    height = float(values["second_position"][-1]) + float(values["second_velocity"][-1]) ** 2 \
        / (2.0 * gravity) - level
    if not height > 0.0:
        raise ParameterError("second_position", f"ball 1's apex is not above the level where "
                             f"it is hit ({level:g} m)")
    phase = float(values["initial_phase"])
    return (phase if phase <= 0.5 else phase - 1.0) * physics.bounce_period(height, gravity)


def _two_ball_start(level: Callable[[Mapping[str, Any]], float],
                    gravity: Callable[[Mapping[str, Any]], float]
                    ) -> Callable[[Mapping[str, Any]], tuple[FloatArray, FloatArray]]:
    """The two balls' start, stacked (ball 0 then ball 1): ball 0 at initial_position, ball 1
    flown back by its delay from (second_position, second_velocity) (3)."""
    def start(values: Mapping[str, Any]) -> tuple[FloatArray, FloatArray]:
        first_p, first_v = _vector_start(values)
        g = gravity(values)
        delay = _second_ball_delay(values, level(values), g)
        second_p, second_v = ballistics.flight(np.array(values["second_position"], dtype=float),
                                               np.array(values["second_velocity"], dtype=float),
                                               -delay, g)
        return np.concatenate([first_p, second_p]), np.concatenate([first_v, second_v])
    return start


def _two_ball_start_check(level: Callable[[Mapping[str, Any]], float],
                          gravity: Callable[[Mapping[str, Any]], float], dimension: int,
                          ) -> Callable[[Mapping[str, Any]], None]:
    start = _two_ball_start(level, gravity)

    def check(values: Mapping[str, Any]) -> None:
        positions, _ = start(values)
        for index in range(2):
            position = positions[index * dimension:(index + 1) * dimension]
            name = "initial_position" if index == 0 else "second_position"
            if not position[-1] > level(values) + 1e-6:  # not on it either (round-off)
                raise ParameterError(name if index == 0 else "initial_phase",
                                     f"ball {index} would start at or below the level where it "
                                     f"is hit ({level(values):g} m)")
            if dimension == 3 and math.hypot(position[0], position[1]) < 1e-3:
                raise ParameterError(name, f"ball {index} starts on the base's axis, where its "
                                     "azimuth is undefined")
    return check

LINE = System(
    name="line", summary="the gedanken juggler: a ball and a robot on a vertical line (§2)",
    laws=("original",), joint_names=("robot",), axes=(2,),
    physics=(physics.GRAVITY, physics.restitution(0.7),
             ParamSpec("robot_lower_limit", "float", -1.5, "lowest position of the robot's "
                       "shaft", "m", minimum=-START_REACH, maximum=START_REACH),
             ParamSpec("robot_upper_limit", "float", 1.5, "highest position of the robot's "
                       "shaft", "m", minimum=-START_REACH, maximum=START_REACH)),
    start=(ParamSpec("initial_height", "float", 0.5, "height at which each ball starts at "
                     "rest", "m", minimum=0.0, maximum=START_REACH, exclusive_minimum=True),),
    control_module="juggler_control.line_law", world_module="juggler_sim.line",
    start_state=_line_start, vertical_gravity=_vertical)

PLANAR = System(
    name="planar", summary="a puck on an incline batted by a revolute bar (§3.1.1, §4)",
    laws=("original", "modified"), joint_names=("bar_joint",), axes=(0, 2),
    physics=(physics.GRAVITY, INCLINE, BAR_LENGTH, physics.restitution(0.7), JOINT_LIMIT,
             SERVO_VELOCITY_LIMIT),
    start=(ParamSpec("initial_position", "vector", (0.45, 0.6), "where each ball starts (x "
                     "along the incline's horizontal, z up the incline)", "m", length=2,
                     minimum=-START_REACH, maximum=START_REACH),
           ParamSpec("initial_velocity", "vector", (0.0, 0.0), "each ball's start velocity "
                     "(x, z)", "m/s", length=2, minimum=-100.0, maximum=100.0)),
    control_module="juggler_control.planar_law", world_module="juggler_sim.planar",
    start_state=_vector_start, vertical_gravity=_incline, start_check=_above_floor,
    variants=(Balls(
        2, control_module="juggler_control.two_ball_law:PLANAR",
        world_module="juggler_sim.multi_ball:PLANAR",
        start=(ParamSpec("initial_position", "vector", (0.3, 0.6), "where ball 0 starts (x "
                         "along the incline's horizontal, z up the incline)", "m", length=2,
                         minimum=-START_REACH, maximum=START_REACH),
               ParamSpec("initial_velocity", "vector", (0.0, 0.0), "ball 0's start velocity "
                         "(x, z)", "m/s", length=2, minimum=-100.0, maximum=100.0),
               *_second_ball(2, (0.55, 0.45))),
        start_state=_two_ball_start(lambda values: 0.0, _incline),
        start_check=_two_ball_start_check(lambda values: 0.0, _incline, 2)),))

SPATIAL = System(
    name="spatial", summary="a three-joint arm with a paddle, batting a ball in 3-D (§3.1.2)",
    laws=("original", "modified"), joint_names=JOINT_NAMES, axes=(0, 1, 2),
    physics=(*SPATIAL_PHYSICS_PARAMS, *ARM_PARAMS),
    start=(ParamSpec("initial_position", "vector", (0.5, 0.0, 0.8), "where each ball starts "
                     "(x, y, z), world frame (the default is the default target apex)", "m",
                     length=3, minimum=-START_REACH, maximum=START_REACH),
           ParamSpec("initial_velocity", "vector", (0.0, 0.0, 0.0), "each ball's start "
                     "velocity (x, y, z)", "m/s", length=3, minimum=-100.0, maximum=100.0)),
    control_module="juggler_control.spatial_law", world_module="juggler_sim.spatial",
    start_state=_vector_start, vertical_gravity=_vertical, start_check=_spatial_start_check,
    variants=(Balls(
        2, control_module="juggler_control.two_ball_law:SPATIAL",
        world_module="juggler_sim.multi_ball:SPATIAL",
        start=(ParamSpec("initial_position", "vector", (0.4845, -0.1237, 0.85), "where ball 0 "
                         "starts (x, y, z), world frame (the default is 5 cm above its default "
                         "target apex)", "m", length=3, minimum=-START_REACH,
                         maximum=START_REACH),
               ParamSpec("initial_velocity", "vector", (0.0, 0.0, 0.0), "ball 0's start "
                         "velocity (x, y, z)", "m/s", length=3, minimum=-100.0, maximum=100.0),
               *_second_ball(3, (0.4845, 0.1237, 0.75))),
        start_state=_two_ball_start(_shoulder, _vertical),
        start_check=_two_ball_start_check(_shoulder, _vertical, 3)),))

SYSTEMS: dict[str, System] = {system.name: system for system in (LINE, PLANAR, SPATIAL)}


def names() -> tuple[str, ...]:
    """The systems' names, in the order of the paper."""
    return tuple(SYSTEMS)


def get(name: str, balls: int = 1) -> System:
    """The system called ``name``, juggling ``balls`` balls (:meth:`System.with_balls`).

    Raises:
        ParameterError: ``system``: 'NAME' is not one of line, planar, spatial; ``balls``: a
            count the system does not offer.
    """
    check_choice("system", name, SYSTEMS)
    return SYSTEMS[name].with_balls(balls)
