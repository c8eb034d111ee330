"""The mirror law of the line ("gedanken") juggler, section 2 of the paper, and its analysis.

Heights in m (up positive, the mirror plane at 0), velocities in m/s, energies per unit
mass in J/kg (m²/s²), gains ``kappa0`` dimensionless and ``kappa1`` in s²/m².

Project convention (derived in ``docs/line_juggler.md``): the robot mirrors the ball with
gain ``-k``,

    r = -k(w) b,   k(w) = κ0 + κ1 (η* - η),   η = ½ ḃ² + γ b,

so that κ1 > 0 is the stabilising energy feedback, κ0 = (1 - α)/(1 + α) puts the fixed
point of the apex map at the target, and (8), (9) hold as printed. η is constant in flight,
so k is constant in flight and the reference is a parabola between impacts.

Pure numpy, no rclpy: the ROS control node and the in-process runner both use it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np
from juggler_core.elementwise import joined, split
from juggler_core.errors import ParameterError
from juggler_core.joints import JointReference
from juggler_core.params import ParamSpec
from numpy.typing import ArrayLike, NDArray

from juggler_core import ballistics, physics

FloatArray = NDArray[np.float64]

#: The law's own parameters; gravity, restitution, the robot's limits and the start are the
#: system's (juggler_core.registry.LINE).
LAW_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("apex_height", "float", 1.0, "target apex height b̄* above the mirror plane",
              "m", minimum=0.0, maximum=20.0, exclusive_minimum=True),
    ParamSpec("kappa1", "float", 0.02, "energy feedback gain κ1 (positive stabilises; stable "
              "for 0 < κ1 < 1/((1+α) γ apex_height) with the default kappa0)", "s^2/m^2",
              minimum=-10.0, maximum=10.0),
    ParamSpec("kappa0", "float", None, "constant mirror gain κ0; default (1-α)/(1+α), which "
              "makes the target apex a fixed point", "", minimum=-1.0, maximum=1.0),
)


@dataclass(frozen=True)
class LineConfig:
    """Resolved parameters of the line mirror law.

    Attributes:
        gravity: γ [m/s²].
        restitution: α [-], in [0, 1].
        apex_height: target apex b̄* [m], > 0.
        kappa1: energy gain κ1 [s²/m²].
        kappa0: constant gain κ0 [-] (resolved: never None).
        initial_height: the ball starts at rest there [m], > 0.
        robot_lower_limit, robot_upper_limit: travel of the robot's shaft [m].
    """

    gravity: float
    restitution: float
    apex_height: float
    kappa1: float
    kappa0: float
    initial_height: float
    robot_lower_limit: float
    robot_upper_limit: float

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> LineConfig:
        """Build from resolved values and check the constraints between parameters.

        Raises:
            ParameterError: the robot's limits are inconsistent, or the start pose is outside
                them.
        """
        restitution = float(values["restitution"])
        kappa0 = values.get("kappa0")
        config = cls(
            gravity=float(values["gravity"]),
            restitution=restitution,
            apex_height=float(values["apex_height"]),
            kappa1=float(values["kappa1"]),
            kappa0=physics.default_kappa0(restitution) if kappa0 is None else float(kappa0),
            initial_height=float(values["initial_height"]),
            robot_lower_limit=float(values["robot_lower_limit"]),
            robot_upper_limit=float(values["robot_upper_limit"]),
        )
        if config.robot_lower_limit >= config.robot_upper_limit:
            raise ParameterError("robot_upper_limit", "must be above robot_lower_limit")
        # The start's k(w0) is the registry's check (juggler_core.registry.System.check_start);
        # with it in range, the start pose -k(w0) b0 must be inside the shaft's travel.
        start_gain = float(config.gain(config.initial_height, 0.0))
        start = -start_gain * config.initial_height
        if -1.0 < start_gain < 1.0 and not (
                config.robot_lower_limit <= start <= config.robot_upper_limit):
            raise ParameterError("robot_lower_limit", f"the start pose {start:.4g} m is outside "
                                 "the robot's limits")
        return config

    @property
    def target_energy(self) -> float:
        """η* = γ b̄* [J/kg]: the ball's energy at the target apex."""
        return self.gravity * self.apex_height

    @property
    def target_speed(self) -> float:
        """|ḃ*| = sqrt(2 γ b̄*) [m/s]: impact speed of the target orbit."""
        return math.sqrt(2.0 * self.target_energy)

    @property
    def beta(self) -> float:
        """β = (1 + α) κ1 / 2 of (8) [s²/m²]."""
        return 0.5 * (1.0 + self.restitution) * self.kappa1

    @property
    def impact_factor(self) -> float:
        """c = α + (1 + α) κ0 [-]: takeoff/impact speed ratio at the target energy."""
        return self.restitution + (1.0 + self.restitution) * self.kappa0

    def gain(self, height: Any, vertical_velocity: Any) -> Any:
        """k(w) = κ0 + κ1 (η* - η) (5) [-], floats or broadcast arrays."""
        energy = ballistics.scaled_energy(height, vertical_velocity, self.gravity)
        return self.kappa0 + self.kappa1 * (self.target_energy - energy)


class LineMirrorLaw:
    """The controller of the line juggler: one prismatic joint, the robot's shaft.

    ``reference`` evaluates the law and its time derivatives along the ballistic flow:
    η is constant in flight, so k is too and r = -k b, ṙ = -k ḃ, r̈ = -k b̈ = k γ.
    """

    name = "original"
    joint_names: tuple[str, ...] = ("robot",)

    def __init__(self, config: LineConfig) -> None:
        self.config = config

    @property
    def joint_limits(self) -> tuple[FloatArray, FloatArray]:
        """(lower, upper) position limits of each joint, shapes ``(1,)`` [m]."""
        return (np.array([self.config.robot_lower_limit]),
                np.array([self.config.robot_upper_limit]))

    @property
    def gravity(self) -> float:
        """γ [m/s²]."""
        return self.config.gravity

    def gain(self, ball_position: ArrayLike, ball_velocity: ArrayLike) -> FloatArray:
        """(5): k(w) of ball states ``(..., 1)`` [-], shape ``(...)``."""
        position = np.asarray(ball_position, dtype=float)
        velocity = np.asarray(ball_velocity, dtype=float)
        return self.config.gain(position[..., -1], velocity[..., -1])

    def reference(self, ball_position: ArrayLike, ball_velocity: ArrayLike) -> JointReference:
        """Mirror-law reference for ball states ``(..., 1)`` (height, its rate): arrays
        ``(..., 1)`` [m, m/s, m/s²] (one state in plain floats, juggler_core.elementwise)."""
        maths, (height,) = split(ball_position, 1)
        _, (velocity,) = split(ball_velocity, 1)
        position, rate, acceleration = self._terms(height, velocity)
        return JointReference(joined(maths, (position,)), joined(maths, (rate,)),
                              joined(maths, (acceleration,)))

    def reference_floats(self, ball_position: Sequence[float], ball_velocity: Sequence[float]
                         ) -> tuple[list[float], list[float]]:
        """:meth:`reference`'s position and velocity for one ball state ``(1,)`` in plain
        floats [m, m/s]: new lists ``(1,)`` [m, m/s] (the servo tick's path)."""
        (height,), (velocity,) = ball_position, ball_velocity
        position, rate, _ = self._terms(height, velocity)
        return [position], [rate]

    def _terms(self, height: Any, velocity: Any) -> tuple[Any, Any, Any]:
        """(r, ṙ, r̈) of the ball's height and its rate, floats or arrays."""
        config = self.config
        # (5), in the project's sign: r = -k(w) b
        gain = config.gain(height, velocity)
        # (6): ṙ = -k ḃ, k being constant in flight
        return -gain * height, -gain * velocity, gain * config.gravity

    def safe_pose(self) -> JointReference:
        """Hold still at the mirror plane (clipped into the limits): where to wait for a ball."""
        position = min(max(0.0, self.config.robot_lower_limit), self.config.robot_upper_limit)
        return JointReference(np.array([position]), np.zeros(1), np.zeros(1))


def make_controller(config: LineConfig) -> LineMirrorLaw:
    """The controller of a configuration (the line juggler has one law)."""
    return LineMirrorLaw(config)


def controller_from_params(values: Mapping[str, Any], law: str) -> LineMirrorLaw:
    """The registry's factory (juggler_core.registry): the controller for resolved values."""
    return make_controller(LineConfig.from_params(values))


# --- Analysis: the return maps (8), (9) and their fixed point, in the project's sign -------

def return_map(config: LineConfig, impact_velocity: ArrayLike) -> FloatArray:
    """Γ of (8): ball velocity just before an impact [m/s] → just before the next one.

    The general κ0 form is Γ(ḃ) = ḃ [c - β (ḃ² - ḃ*²)], c = α + (1 + α) κ0; with the
    default κ0, c = 1 and this is (8) as printed.
    """
    velocity = np.asarray(impact_velocity, dtype=float)
    target_sq = config.target_speed**2
    # (8): Γ(ḃ) = ḃ [1 - β (ḃ² - ḃ*²)]
    return velocity * (config.impact_factor - config.beta * (velocity**2 - target_sq))


class VerticalLaw(Protocol):
    """What the apex map (9) needs of a law's configuration (line or planar: γ along the
    vertical, α, κ0, κ1, the target apex height)."""

    gravity: float
    restitution: float
    kappa0: float
    kappa1: float
    apex_height: float


def apex_map(config: VerticalLaw, apex: ArrayLike) -> FloatArray:
    """Γ̄ of (9): apex height of one flight [m] → apex height of the next one [m]."""
    apex = np.asarray(apex, dtype=float)
    gain = config.kappa0 + config.kappa1 * config.gravity * (config.apex_height - apex)
    # (9): b̄' = (α + (1 + α) k(w̄))² b̄
    return (config.restitution + (1.0 + config.restitution) * gain) ** 2 * apex


def _scaled_gain(config: LineConfig) -> float:
    """s = (1 + α) κ1 γ [1/m]: slope of the takeoff factor in apex height."""
    return (1.0 + config.restitution) * config.kappa1 * config.gravity


def fixed_point(config: LineConfig) -> float:
    """Apex height of the period-one orbit [m]: b̄* + (c - 1)/s; NaN when there is none."""
    slope = _scaled_gain(config)
    if slope == 0.0:
        return config.apex_height if config.impact_factor == 1.0 else math.nan
    apex = config.apex_height + (config.impact_factor - 1.0) / slope
    return apex if apex > 0.0 else math.nan


def fixed_point_derivative(config: LineConfig) -> float:
    """Γ̄'(b̄_f) = Γ'(ḃ_f) = 1 - 2 s b̄_f [-] (the same in both coordinates, they conjugate)."""
    return 1.0 - 2.0 * _scaled_gain(config) * fixed_point(config)


def physical_interval(config: LineConfig) -> tuple[float, float]:
    """Apex heights [0, b̄_0] between the zeros of (9), κ1 > 0: past b̄_0 the ball is driven down."""
    slope = _scaled_gain(config)
    if slope <= 0.0:
        return 0.0, math.inf
    return 0.0, config.apex_height + config.impact_factor / slope


def critical_point(config: LineConfig) -> float:
    """The single critical point of (9) inside the physical interval [m] (κ1 > 0), else NaN.

    Γ̄'(b̄) = (c - s(b̄ - b̄*)) (c + s b̄* - 3 s b̄): the other zero is the interval's end.
    """
    slope = _scaled_gain(config)
    if slope <= 0.0:
        return math.nan
    return (config.impact_factor + slope * config.apex_height) / (3.0 * slope)


def critical_velocity(config: LineConfig) -> float:
    """The critical impact speed of (8): ḃ_c² = (c + β ḃ*²)/(3β) [m/s] (κ1 > 0), else NaN."""
    if config.beta <= 0.0:
        return math.nan
    return math.sqrt(2.0 * config.gravity * critical_point(config))


def schwarzian(config: LineConfig, impact_speed: ArrayLike) -> FloatArray:
    """Schwarzian derivative S Γ = Γ'''/Γ' - 3/2 (Γ''/Γ')² of (8), in closed form [s²/m²].

    With Γ(v) = v (c' - β v²), c' = c + β ḃ*²: S Γ · Γ'² = -6 β c' - 36 β² v², negative for
    β > 0 and c' > 0 at every v except the critical point (where Γ' = 0).
    """
    speed = np.asarray(impact_speed, dtype=float)
    beta = config.beta
    offset = config.impact_factor + beta * config.target_speed**2
    slope = offset - 3.0 * beta * speed**2
    return (-6.0 * beta * offset - 36.0 * beta**2 * speed**2) / slope**2


def schwarzian_numeric(config: LineConfig, samples: int = 2001) -> tuple[FloatArray, FloatArray]:
    """S Γ of (8) over the physical interval from the polynomial's derivatives, no closed form.

    Returns (speeds [m/s], S [s²/m²]) at ``samples`` points of (0, v_0), the few nearest the
    critical point (where S is -∞) left out.
    """
    target_sq = config.target_speed**2
    # (8) as a polynomial in v: v (c + β ḃ*²) - β v³
    poly = np.polynomial.Polynomial(
        [0.0, config.impact_factor + config.beta * target_sq, 0.0, -config.beta])
    first, second, third = poly.deriv(1), poly.deriv(2), poly.deriv(3)
    top = math.sqrt(2.0 * config.gravity * physical_interval(config)[1])
    speeds = np.linspace(0.0, top, samples)[1:-1]
    keep = np.abs(first(speeds)) > 1e-6 * abs(first(0.0))
    speeds = speeds[keep]
    slope = first(speeds)
    return speeds, third(speeds) / slope - 1.5 * (second(speeds) / slope) ** 2


def kappa1_for(config: LineConfig, impact_factor_total: float) -> float:
    """κ1 [s²/m²] at which c' = c + (1 + α) κ1 η* equals ``impact_factor_total``."""
    return (impact_factor_total - config.impact_factor) / (
        (1.0 + config.restitution) * config.target_energy)


def stability_range(config: LineConfig) -> tuple[float, float]:
    """Open interval of κ1 [s²/m²] where the period-one orbit exists and attracts.

    Γ' at the fixed point is 3 - 2c' with c' = c + (1 + α) κ1 η*: |3 - 2c'| < 1 ⇔ 1 < c' < 2.
    With the default κ0 this is 0 < κ1 < 1/((1 + α) γ b̄*).
    """
    return kappa1_for(config, 1.0), kappa1_for(config, 2.0)


def period_doubling_threshold(config: LineConfig) -> float:
    """κ1 [s²/m²] where Γ'(fixed point) = -1: the period-one orbit flips to period two."""
    return kappa1_for(config, 2.0)


def loss_threshold(config: LineConfig) -> float:
    """κ1 [s²/m²] past which the physical interval is no longer invariant (boundary crisis).

    In u = v sqrt(β/c') the map (8) is u' = c' u (1 - u²), whose maximum c' 2/(3√3) leaves
    [0, 1] for c' > 3√3/2: past it almost every orbit is eventually driven down.
    """
    return kappa1_for(config, 1.5 * math.sqrt(3.0))


# --- Ideal tracking, many runs at once ---------------------------------------------------

DROP_NONE, DROP_DRIVEN_DOWN, DROP_LOW_APEX, DROP_WORKSPACE, DROP_ROBOT_LIMIT = range(5)
DROP_REASONS = ("", "driven down", "apex below min_apex_height", "left the workspace",
                "robot hit a limit")


class IdealBatch(NamedTuple):
    """Apex heights of many ideal-tracking runs.

    Attributes:
        apex: shape ``(impacts, n)`` [m], NaN after a run has lost its ball.
        lost_at: shape ``(n,)``, index of the impact where the ball was lost, -1 if never.
        reason: shape ``(n,)``, index into ``DROP_REASONS``.
    """

    apex: FloatArray
    lost_at: NDArray[np.int64]
    reason: NDArray[np.int64]


def ideal_batch(
    config: LineConfig,
    impacts: int,
    kappa1: ArrayLike | None = None,
    initial_height: ArrayLike | None = None,
    min_apex_height: float = 0.0,
    workspace_height: float = math.inf,
) -> IdealBatch:
    """Ideal-mode simulation of ``n`` runs at once: ball from rest, impacts at b = 0.

    Each step is the physics, not the map (9): the exact fall to the mirror plane (3), the
    robot's velocity there (6), the restitution law (4). ``kappa1`` and ``initial_height``
    (shapes ``(n,)`` or scalars, default the config's) broadcast against each other.
    """
    gains = np.asarray(config.kappa1 if kappa1 is None else kappa1, dtype=float)
    heights = np.asarray(config.initial_height if initial_height is None else initial_height,
                         dtype=float)
    gains, heights = np.broadcast_arrays(gains, heights)
    gains, heights = gains.ravel().copy(), heights.ravel().copy()
    count = gains.size
    gravity, restitution = config.gravity, config.restitution
    normal = np.ones((count, 1))
    position = heights[:, None]
    velocity = np.zeros((count, 1))
    apex = np.full((impacts, count), np.nan)
    lost_at = np.full(count, -1, dtype=np.int64)
    reason = np.zeros(count, dtype=np.int64)
    alive = np.ones(count, dtype=bool)
    for index in range(impacts):
        height, rate = position[:, 0], velocity[:, 0]
        # (7) generalised to a start above the plane: the next root of b(t) = 0
        root = np.sqrt(np.maximum(rate * rate + 2.0 * gravity * height, 0.0))
        flight_time = (rate + root) / gravity
        position, velocity = ballistics.flight(position, velocity, flight_time, gravity)
        energy = ballistics.scaled_energy(position[:, 0], velocity[:, 0], gravity)
        gain = config.kappa0 + gains * (config.target_energy - energy)
        # (6): the robot's velocity at the impact
        robot_velocity = -gain[:, None] * velocity
        velocity = ballistics.collide(velocity, robot_velocity, normal, restitution)
        takeoff = velocity[:, 0]
        top = ballistics.apex_height(position[:, 0], takeoff, gravity)
        next_gain = config.kappa0 + gains * (
            config.target_energy - ballistics.scaled_energy(position[:, 0], takeoff, gravity))
        lowest = np.minimum(0.0, -next_gain * top)
        highest = np.maximum(0.0, -next_gain * top)
        code = np.select(
            [takeoff <= 0.0, top < min_apex_height, top > workspace_height,
             (lowest < config.robot_lower_limit) | (highest > config.robot_upper_limit)],
            [DROP_DRIVEN_DOWN, DROP_LOW_APEX, DROP_WORKSPACE, DROP_ROBOT_LIMIT], DROP_NONE)
        newly = alive & (code != DROP_NONE)
        lost_at[newly] = index
        reason[newly] = code[newly]
        alive &= ~newly
        apex[index] = np.where(alive, top, np.nan)
        # Lost runs keep a harmless state so the arithmetic stays finite.
        position = np.where(alive[:, None], position, 0.0)
        velocity = np.where(alive[:, None], velocity, 1.0)
    return IdealBatch(apex, lost_at, reason)
