"""Mirror laws of the spatial juggler: the law (13) and its solvable modification.

Notation (docs/spatial_juggler.md derives every sign): S the shoulder, p = b - S the ball
relative to it, (φ_b, ε_b, ρ) = g⁻¹(b) its azimuth, elevation and distance, ρ_h = √(p_x²+p_y²)
its horizontal radius. The target apex b* is at height ``apex_height``, horizontal radius
``apex_radius`` from the base axis and azimuth ``apex_azimuth``; e_r = (cos φ*, sin φ*, 0) and
e_t = (-sin φ*, cos φ*, 0) are the target's radial and lateral directions, and

    x = (b - b*)·e_r, ẋ = ḃ·e_r   (radial error and rate),   y = (b - b*)·e_t, ẏ = ḃ·e_t (lateral)
    η = ½ ḃ_z² + γ p_z,  η* = γ (apex_height - shoulder_height),  k(w) = κ0 + κ1 (η* - η)   (5)

Both laws reflect the ball's elevation with the gain -k (docs/conventions.md) and keep the yaw
on the ball's azimuth, so the ball is always over the roll axis:

    original (13):  yaw = φ_b,  shoulder = -k ε_b + l1(w),               roll = l2(w)
    modified:       yaw = φ_b,  shoulder = -k ε_b + (1 + k) atan2(h(w̄), ρ_h),  roll = l2(w̄)

    l1(w) = κ_r x + κ_ṙ ẋ  [rad] κ_r = ``radial_gain`` [rad/m], κ_ṙ = ``radial_rate_gain`` [s·rad/m]
    l2(w) = κ_l y + κ_l̇ ẏ   [rad]   κ_l = ``lateral_gain``, κ_l̇ = ``lateral_rate_gain`` (same units)
    h(w̄) = ρ* l1(w̄)/(1 + k)  [m]   ρ* = ``apex_radius``, w̄ = F^{t_a}(w) the current apex (17)

Positive gains stabilise: a ball beyond the target radius (x > 0) meets a paddle tilted up by
≈ l1/(1 + k), whose normal leans back towards the base; a ball ahead in azimuth (y > 0) meets
a paddle rolled by l2 > 0, whose normal leans towards decreasing azimuth.

The original law hits where ε_b (1 + k) = l1(t) (transcendental, like (14)). The modified law
passes the PD terms, evaluated at the apex of the current flight (constant along it, like (15)),
through the inverse kinematics: the shoulder mirrors the elevation of the point at the ball's
horizontal position and height h above S, so it hits where ε_b = atan2(h, ρ_h), i.e. where
p_z(t) = h: a quadratic in t (:func:`juggler_control.spatial_return_map.impact_time`).

Pure numpy, no rclpy; every function takes batches ``(..., 3)``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from juggler_core.elementwise import ARRAY, SCALAR, Maths, joined, split
from juggler_core.errors import ParameterError
from juggler_core.joints import JointReference
from juggler_core.params import ParamSpec
from juggler_core.spatial_arm import JOINT_NAMES, ArmGeometry
from numpy.typing import ArrayLike, NDArray

from juggler_core import physics, registry

FloatArray = NDArray[np.float64]

LAWS = registry.SPATIAL.laws

LAW_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("apex_height", "float", 0.8, "target apex height above the base (world z)", "m",
              minimum=0.0, maximum=20.0, exclusive_minimum=True),
    ParamSpec("apex_radius", "float", 0.5, "target apex's horizontal distance from the base "
              "axis", "m", minimum=0.0, maximum=5.0, exclusive_minimum=True),
    ParamSpec("apex_azimuth", "float", 0.0, "target apex's azimuth about the base axis "
              "(from world x towards y)", "rad", minimum=-math.pi, maximum=math.pi),
    ParamSpec("kappa0", "float", None, "κ0: mirror gain at the target energy; default "
              "(1 - restitution)/(1 + restitution), which puts the fixed point at the target",
              "", minimum=-1.0, maximum=1.0),
    ParamSpec("kappa1", "float", 0.04, "κ1: energy feedback gain of k(w) (> 0 stabilises; "
              "the vertical eigenvalue is 1 - 2 (1+α) κ1 γ (apex_height - shoulder_height))",
              "s^2/m^2", minimum=-10.0, maximum=10.0),
    ParamSpec("radial_gain", "float", 0.17, "κ_r: proportional gain of the radial term l1",
              "rad/m", minimum=-20.0, maximum=20.0),
    ParamSpec("radial_rate_gain", "float", 0.12, "κ_ṙ: derivative gain of the radial term l1",
              "rad·s/m", minimum=-20.0, maximum=20.0),
    ParamSpec("lateral_gain", "float", 0.15, "κ_l: proportional gain of the lateral (roll) "
              "term l2", "rad/m", minimum=-20.0, maximum=20.0),
    ParamSpec("lateral_rate_gain", "float", 0.11, "κ_l̇: derivative gain of the lateral (roll) "
              "term l2", "rad·s/m", minimum=-20.0, maximum=20.0),
)


@dataclass(frozen=True)
class SpatialLawConfig:
    """A spatial mirror law's constants.

    Attributes:
        law: ``original`` (13) or ``modified`` (the solvable form).
        arm: the arm's geometry and joint limits.
        gravity: γ [m/s²]; restitution: α [-] (for the default κ0 and the analyses).
        apex_height: target apex height, world z [m]; apex_radius: its horizontal radius ρ* [m];
        apex_azimuth: its azimuth φ* [rad].
        kappa0: κ0 [-] (resolved); kappa1: κ1 [s²/m²].
        radial_gain, lateral_gain: κ_r, κ_l [rad/m]; radial_rate_gain, lateral_rate_gain:
            κ_ṙ, κ_l̇ [rad·s/m].
    """

    law: str
    arm: ArmGeometry
    gravity: float
    restitution: float
    apex_height: float
    apex_radius: float
    apex_azimuth: float
    kappa0: float
    kappa1: float
    radial_gain: float
    radial_rate_gain: float
    lateral_gain: float
    lateral_rate_gain: float

    @classmethod
    def from_params(cls, values: Mapping[str, Any], law: str) -> SpatialLawConfig:
        """From resolved values of the system's table.

        Raises:
            ParameterError: an unknown law, a target apex not above the shoulder or off the
                paddle, or κ0 outside (-1, 1).
        """
        if law not in LAWS:
            raise ParameterError("law", f"'{law}' is not one of {', '.join(LAWS)}")
        restitution = float(values["restitution"])
        kappa0 = values.get("kappa0")
        kappa0 = physics.default_kappa0(restitution) if kappa0 is None else float(kappa0)
        config = cls(
            law=law, arm=ArmGeometry.from_params(values), gravity=float(values["gravity"]),
            restitution=restitution, apex_height=float(values["apex_height"]),
            apex_radius=float(values["apex_radius"]), apex_azimuth=float(values["apex_azimuth"]),
            kappa0=kappa0, kappa1=float(values["kappa1"]),
            radial_gain=float(values["radial_gain"]),
            radial_rate_gain=float(values["radial_rate_gain"]),
            lateral_gain=float(values["lateral_gain"]),
            lateral_rate_gain=float(values["lateral_rate_gain"]))
        arm = config.arm
        if config.apex_height <= arm.shoulder_height:
            raise ParameterError("apex_height", f"{config.apex_height:g} m is not above the "
                                 f"shoulder (shoulder_height {arm.shoulder_height:g} m)")
        if not arm.paddle_inner_radius < config.apex_radius < arm.paddle_outer_radius:
            raise ParameterError("apex_radius", f"{config.apex_radius:g} m is off the paddle "
                                 f"({arm.paddle_inner_radius:g} to {arm.paddle_outer_radius:g} m)")
        if not -1.0 < config.kappa0 < 1.0:
            raise ParameterError("kappa0", f"{config.kappa0:g} is outside (-1, 1)")
        return config

    @property
    def target_energy(self) -> float:
        """η* = γ (apex_height - shoulder_height) [J/kg]: energy of the target apex above S."""
        return self.gravity * (self.apex_height - self.arm.shoulder_height)

    @property
    def target_apex(self) -> FloatArray:
        """b*, shape ``(3,)`` [m], world frame."""
        return np.array([self.apex_radius * math.cos(self.apex_azimuth),
                         self.apex_radius * math.sin(self.apex_azimuth), self.apex_height])

    @property
    def radial_direction(self) -> FloatArray:
        """e_r = (cos φ*, sin φ*, 0), shape ``(3,)``."""
        return np.array([math.cos(self.apex_azimuth), math.sin(self.apex_azimuth), 0.0])

    @property
    def lateral_direction(self) -> FloatArray:
        """e_t = (-sin φ*, cos φ*, 0), shape ``(3,)``: towards increasing azimuth."""
        return np.array([-math.sin(self.apex_azimuth), math.cos(self.apex_azimuth), 0.0])


def atan2_derivatives(y: Any, y_rate: Any, y_accel: Any, x: Any, x_rate: Any, x_accel: Any,
                      maths: Maths = ARRAY) -> tuple[Any, Any, Any]:
    """θ = atan2(y, x) and its first two time derivatives from those of x and y (floats with
    :data:`~juggler_core.elementwise.SCALAR`, arrays with ``ARRAY``).

    θ̇ = (x ẏ - y ẋ)/r², θ̈ = (x ÿ - y ẍ)/r² - 2 θ̇ (x ẋ + y ẏ)/r², r² = x² + y².
    """
    radius_sq = x * x + y * y
    rate = (x * y_rate - y * x_rate) / radius_sq
    accel = ((x * y_accel - y * x_accel) - 2.0 * rate * (x * x_rate + y * y_rate)) / radius_sq
    return maths.atan2(y, x), rate, accel


class SpatialMirrorLaw:
    """A spatial mirror law as a controller (juggler_control.controller.Controller).

    ``joint_names`` = ("yaw", "shoulder", "roll"); ``reference(ball_position, ball_velocity)``
    returns the law and its first two time derivatives along the ballistic flow (the servo's
    feed-forward), for one state or a batch in numpy, and ``reference_floats`` the law and
    its rate for one state in plain floats (the servo tick), by the same code
    (:mod:`juggler_core.elementwise`); ``safe_pose()`` is the paddle level under the target;
    ``joint_limits`` = (lower, upper) [rad]. Use :func:`make_controller` to get the one a
    config names.
    """

    name = ""
    joint_names: tuple[str, ...] = JOINT_NAMES

    def __init__(self, config: SpatialLawConfig) -> None:
        self.config = config
        self._shoulder = config.arm.shoulder_height
        self._target_energy = config.target_energy
        self._target = tuple(config.target_apex.tolist())
        self._radial = tuple(config.radial_direction[:2].tolist())
        self._lateral = tuple(config.lateral_direction[:2].tolist())

    @property
    def joint_limits(self) -> tuple[FloatArray, FloatArray]:
        """(lower, upper) joint position limits, each shape ``(3,)`` [rad]."""
        return self.config.arm.lower, self.config.arm.upper

    @property
    def gravity(self) -> float:
        """γ [m/s²]."""
        return self.config.gravity

    def safe_pose(self) -> JointReference:
        """Yaw at the target's azimuth, the paddle level, no roll [rad], at rest."""
        return JointReference(np.array([self.config.apex_azimuth, 0.0, 0.0]), np.zeros(3),
                              np.zeros(3))

    def _gain(self, height: Any, vertical_velocity: Any) -> Any:
        """(5): k(w) = κ0 + κ1 (η* - η), η = ½ ḃ_z² + γ (b_z - shoulder_height) [-]."""
        c = self.config
        energy = 0.5 * vertical_velocity * vertical_velocity + c.gravity * (
            height - self._shoulder)
        return c.kappa0 + c.kappa1 * (self._target_energy - energy)

    def gain(self, ball_position: ArrayLike, ball_velocity: ArrayLike) -> FloatArray:
        """(5) for ball states ``(..., 3)`` [-], shape ``(...)``."""
        position = np.asarray(ball_position, dtype=float)
        velocity = np.asarray(ball_velocity, dtype=float)
        return self._gain(position[..., 2], velocity[..., 2])

    def reference(self, ball_position: ArrayLike, ball_velocity: ArrayLike) -> JointReference:
        """Joint reference for ball states ``(..., 3)`` [m, m/s]: arrays ``(..., 3)`` [rad, rad/s,
        rad/s²], the law and its derivatives along the free flight through that state."""
        maths, (bx, by, bz) = split(ball_position, 3)
        _, (vx, vy, vz) = split(ball_velocity, 3)
        terms = self._reference_terms(maths, bx, by, bz, vx, vy, vz)
        return JointReference(joined(maths, terms[0:3]), joined(maths, terms[3:6]),
                              joined(maths, terms[6:9]))

    def reference_floats(self, ball_position: Sequence[float], ball_velocity: Sequence[float]
                         ) -> tuple[list[float], list[float]]:
        """:meth:`reference`'s position and velocity for one ball state ``(3,)`` in plain
        floats [m, m/s]: new lists ``(3,)`` [rad, rad/s] (the servo tick's path)."""
        bx, by, bz = ball_position
        vx, vy, vz = ball_velocity
        yaw, shoulder, roll, yaw_rate, shoulder_rate, roll_rate, *_ = self._reference_terms(
            SCALAR, bx, by, bz, vx, vy, vz)
        return [yaw, shoulder, roll], [yaw_rate, shoulder_rate, roll_rate]

    def _reference_terms(self, maths: Maths, bx: Any, by: Any, bz: Any, vx: Any, vy: Any,
                         vz: Any) -> tuple[Any, ...]:
        """(yaw, shoulder, roll), their rates and their accelerations, floats or arrays."""
        c = self.config
        gravity = c.gravity
        px, py, pz = bx, by, bz - self._shoulder
        radius = maths.hypot(px, py)
        radius_rate = (px * vx + py * vy) / radius
        radius_accel = (vx * vx + vy * vy - radius_rate * radius_rate) / radius
        zero = 0.0 * vx
        azimuth, azimuth_rate, azimuth_accel = atan2_derivatives(
            py, vy, zero, px, vx, zero, maths)
        elevation, elevation_rate, elevation_accel = atan2_derivatives(
            pz, vz, zero - gravity, radius, radius_rate, radius_accel, maths)
        gain = self._gain(bz, vz)
        (ex, ey), (tx, ty), target = self._radial, self._lateral, self._target
        dx, dy = bx - target[0], by - target[1]
        radial, radial_rate = dx * ex + dy * ey, vx * ex + vy * ey
        lateral, lateral_rate = dx * tx + dy * ty, vx * tx + vy * ty
        # yaw = φ_b, kept continuous about the target's azimuth (wrapped into [-π, π))
        yaw = c.apex_azimuth + ((azimuth - c.apex_azimuth + math.pi) % (2.0 * math.pi)
                                - math.pi)
        shoulder, roll = self._terms(
            maths, gain, radius, radius_rate, radius_accel, elevation, elevation_rate,
            elevation_accel, radial, radial_rate, lateral, lateral_rate, vz)
        return (yaw, shoulder[0], roll[0], azimuth_rate, shoulder[1], roll[1],
                azimuth_accel, shoulder[2], roll[2])

    def _terms(self, maths, gain, radius, radius_rate, radius_accel, elevation, elevation_rate,
               elevation_accel, radial, radial_rate, lateral, lateral_rate, vertical_rate):
        """(shoulder, roll) as (value, rate, acceleration) triples; defined by each law."""
        raise NotImplementedError


class OriginalSpatialLaw(SpatialMirrorLaw):
    """(13): shoulder = -k ε_b + l1(w), roll = l2(w), PD terms on the current ball state.

    Along the flight k is constant, ẍ = ÿ = 0, so l̇1 = κ_r ẋ, l̈1 = 0 (and the same for l2).
    """

    name = "original"

    def _terms(self, maths, gain, radius, radius_rate, radius_accel, elevation, elevation_rate,
               elevation_accel, radial, radial_rate, lateral, lateral_rate, vertical_rate):
        c = self.config
        # (13): l1 = κ_r x + κ_ṙ ẋ, shoulder = -k ε_b + l1
        l1 = c.radial_gain * radial + c.radial_rate_gain * radial_rate
        shoulder = (-gain * elevation + l1, -gain * elevation_rate + c.radial_gain * radial_rate,
                    -gain * elevation_accel)
        # (13): roll = l2 = κ_l y + κ_l̇ ẏ
        roll = (c.lateral_gain * lateral + c.lateral_rate_gain * lateral_rate,
                c.lateral_gain * lateral_rate, 0.0 * lateral)
        return shoulder, roll


class ModifiedSpatialLaw(SpatialMirrorLaw):
    """Solvable law: shoulder = -k ε_b + (1 + k) atan2(h(w̄), ρ_h), roll = l2(w̄).

    The apex w̄ of the current flight, hence k, h and l2(w̄), is constant along the flight; the
    mirrored point (ρ_h(t) along the ball's azimuth, h above S) moves with the ball's radius.
    """

    name = "modified"

    def apex_terms(self, ball_position: ArrayLike, ball_velocity: ArrayLike
                   ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(k, h [m], roll l2(w̄) [rad]) of the flight through each state, shapes ``(...)``."""
        position = np.asarray(ball_position, dtype=float)
        velocity = np.asarray(ball_velocity, dtype=float)
        (ex, ey), (tx, ty), target = self._radial, self._lateral, self._target
        dx, dy = position[..., 0] - target[0], position[..., 1] - target[1]
        vx, vy = velocity[..., 0], velocity[..., 1]
        radial_rate, lateral_rate = vx * ex + vy * ey, vx * tx + vy * ty
        to_apex = velocity[..., 2] / self.config.gravity
        radial = dx * ex + dy * ey + radial_rate * to_apex
        lateral = dx * tx + dy * ty + lateral_rate * to_apex
        return self._apex_terms(self._gain(position[..., 2], velocity[..., 2]), radial,
                                radial_rate, lateral, lateral_rate)

    def _apex_terms(self, gain, apex_radial, radial_rate, apex_lateral, lateral_rate):
        c = self.config
        # l1(w̄) on the apex state (17); h = ρ* l1(w̄)/(1 + k)
        height = c.apex_radius * (c.radial_gain * apex_radial + c.radial_rate_gain * radial_rate
                                  ) / (1.0 + gain)
        roll = c.lateral_gain * apex_lateral + c.lateral_rate_gain * lateral_rate
        return gain, height, roll

    def _terms(self, maths, gain, radius, radius_rate, radius_accel, elevation, elevation_rate,
               elevation_accel, radial, radial_rate, lateral, lateral_rate, vertical_rate):
        # w̄ = F^{t_a}(w): the horizontal errors at the apex, t_a = ḃ_z/γ (17)
        to_apex = vertical_rate / self.config.gravity
        _, height, roll = self._apex_terms(gain, radial + radial_rate * to_apex, radial_rate,
                                           lateral + lateral_rate * to_apex, lateral_rate)
        zero = 0.0 * height
        mirrored, mirrored_rate, mirrored_accel = atan2_derivatives(
            height, zero, zero, radius, radius_rate, radius_accel, maths)
        # shoulder = -k ε_b + (1 + k) [g⁻¹]_2(point at ρ_h, h above S)
        shoulder = (-gain * elevation + (1.0 + gain) * mirrored,
                    -gain * elevation_rate + (1.0 + gain) * mirrored_rate,
                    -gain * elevation_accel + (1.0 + gain) * mirrored_accel)
        return shoulder, (roll, zero, zero)


def make_controller(config: SpatialLawConfig) -> SpatialMirrorLaw:
    """The controller of ``config.law``."""
    return (OriginalSpatialLaw if config.law == "original" else ModifiedSpatialLaw)(config)


def controller_from_params(values: Mapping[str, Any], law: str) -> SpatialMirrorLaw:
    """The registry's factory (juggler_core.registry): the ``law`` for resolved values."""
    return make_controller(SpatialLawConfig.from_params(values, law))
