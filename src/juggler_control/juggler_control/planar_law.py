"""Mirror laws of the planar juggler: the original law (12) and the solvable law (15).

Both laws reflect the ball's angle θ_b = [g⁻¹]_1(b) (11) with the gain -k(w) (the project's
sign convention, docs/conventions.md) and add a horizontal regulation term:

    original (12):  θ_r = -k(w) θ_b + l(w),               l(w) = κ10 (b_x - x*) + κ11 ḃ_x   [rad]
    modified (15):  θ_r = -k(w) θ_b + (1 + k(w)) φ(w̄),   φ(w̄) = atan λ(w̄)
                    λ(w̄) = κ10 (b̄_x - x*) + κ11 ḃ̄_x                                      [-]

with k(w) = κ0 + κ1 (η* - η), η = ½ ḃ_z² + γ b_z, η* = γ h*, x* = ``apex_x``, h* = ``apex_height``,
and w̄ = F^{t_a}(w) the apex of the ball's current flight (17). φ is the angle of the target point
l(w̄) = (b̄_x, λ b̄_x) straight below the apex, so the PD term enters through the inverse
kinematics (15) and the impact condition θ_b = φ is the quadratic (16) b_z = λ b_x.

Along a free flight k, λ and w̄ are constant, so the impact of the original law happens where
θ_b (1 + k) = l(t) (the transcendental (14)) and the modified law's where θ_b = φ. Both are
expressed by :meth:`PlanarMirrorLaw.impact_angle_along_flight` as "θ_b(t) meets a polynomial in
t", which the world solves exactly (juggler_core.planar_kinematics.first_descending_crossing).

Units: κ0 [-], κ1 [s²/m²], κ10 [rad/m] (original) or [1/m] (modified, a slope ≈ rad/m for small
angles), κ11 [rad·s/m] or [s/m]; positions m, velocities m/s, angles rad.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from juggler_core.elementwise import SCALAR, Maths, joined, split
from juggler_core.errors import ParameterError
from juggler_core.joints import JointReference
from juggler_core.params import ParamSpec
from juggler_core.planar_kinematics import MIN_DISTANCE, Crossing, incline_gravity

from juggler_core import physics, registry

LAWS = registry.PLANAR.laws

LAW_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("apex_height", "float", 0.5, "target apex height h* above the pivot, up the incline",
              unit="m", minimum=0.0, maximum=20.0, exclusive_minimum=True),
    ParamSpec("apex_x", "float", 0.4, "target horizontal position x* of the apex (and impact)",
              unit="m", minimum=0.0, maximum=20.0, exclusive_minimum=True),
    ParamSpec("kappa0", "float", None, "κ0: mirror gain at the target energy; default "
              "(1 - restitution) / (1 + restitution), which puts the fixed point at the target",
              unit="-", minimum=-1.0, maximum=1.0),
    ParamSpec("kappa1", "float", 0.08, "κ1: energy feedback gain of k(w) (> 0 stabilises)",
              unit="s²/m²", minimum=-10.0, maximum=10.0),
    ParamSpec("kappa10", "float", 0.1, "κ10: proportional gain of the horizontal term",
              unit="rad/m", minimum=-20.0, maximum=20.0),
    ParamSpec("kappa11", "float", 0.22, "κ11: derivative gain of the horizontal term",
              unit="rad·s/m", minimum=-20.0, maximum=20.0),
)


@dataclass(frozen=True)
class PlanarLawConfig:
    """A planar mirror law's constants.

    Attributes:
        gravity: effective gravity γ = g·sin(incline) [m/s²].
        restitution: α [-] (used for the default κ0 and by the analyses).
        apex_height: target apex height h* [m].
        apex_x: target horizontal apex position x* [m].
        kappa0: κ0 [-]; kappa1: κ1 [s²/m²]; kappa10: κ10 [rad/m]; kappa11: κ11 [rad·s/m].
        bar_length: the bar's reach [m].
        joint_limit: the bar angle's limit, |θ_r| ≤ joint_limit [rad].
        velocity_limit: the bar's angular velocity limit [rad/s].
    """

    gravity: float
    restitution: float
    apex_height: float
    apex_x: float
    kappa0: float
    kappa1: float
    kappa10: float
    kappa11: float
    bar_length: float
    joint_limit: float
    velocity_limit: float

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> PlanarLawConfig:
        """From resolved parameter values (the system's whole table)."""
        restitution = float(values["restitution"])
        kappa0 = values.get("kappa0")
        if kappa0 is None:
            kappa0 = physics.default_kappa0(restitution)
        config = cls(
            gravity=incline_gravity(float(values["gravity"]), float(values["incline"])),
            restitution=restitution,
            apex_height=float(values["apex_height"]),
            apex_x=float(values["apex_x"]),
            kappa0=float(kappa0),
            kappa1=float(values["kappa1"]),
            kappa10=float(values["kappa10"]),
            kappa11=float(values["kappa11"]),
            bar_length=float(values["bar_length"]),
            joint_limit=float(values["joint_limit"]),
            velocity_limit=float(values["servo_velocity_limit"]),
        )
        if not config.apex_x < config.bar_length:
            raise ParameterError("apex_x", f"{config.apex_x:g} m is beyond the bar's reach "
                                 f"(bar_length {config.bar_length:g} m)")
        if not -1.0 < config.kappa0 < 1.0:
            raise ParameterError("kappa0", f"{config.kappa0:g} is outside (-1, 1)")
        return config

    @property
    def target_energy(self) -> float:
        """η* = γ h* [J/kg]."""
        return self.gravity * self.apex_height


class PlanarMirrorLaw:
    """Common part of the two planar laws: the gain k(w), limits, and the reference's derivatives.

    A controller (juggler_control.controller.Controller) for one revolute joint;
    ``velocity_limits`` (shape ``(1,)``) [rad/s] besides the protocol's names.
    """

    name = ""
    joint_names: tuple[str, ...] = ("bar_joint",)

    def __init__(self, config: PlanarLawConfig) -> None:
        self.config = config
        self.velocity_limits = np.array([config.velocity_limit])

    @property
    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bar angle, shapes ``(1,)`` [rad]."""
        return np.array([-self.config.joint_limit]), np.array([self.config.joint_limit])

    @property
    def gravity(self) -> float:
        """γ = g·sin(incline) [m/s²], along -z of the incline's plane."""
        return self.config.gravity

    def safe_pose(self) -> JointReference:
        """The bar horizontal, θ_r = 0 [rad], at rest."""
        return JointReference(np.zeros(1), np.zeros(1), np.zeros(1))

    # The equations are written once on components (floats for one state, arrays for a batch,
    # juggler_core.elementwise); the public methods take states (..., 2).
    def _gain(self, bz: Any, vz: Any) -> Any:
        """(5): k(w) = κ0 + κ1 (η* - η), η = ½ ḃ_z² + γ b_z [-]."""
        c = self.config
        energy = 0.5 * vz * vz + c.gravity * bz
        return c.kappa0 + c.kappa1 * (c.target_energy - energy)

    def gain(self, position: Any, velocity: Any) -> Any:
        """(5) for states ``(..., 2)`` [-], shape ``(...)``."""
        _, (_, bz) = split(position, 2)
        _, (_, vz) = split(velocity, 2)
        return self._gain(bz, vz)

    def _target_angle(self, maths: Maths, bx: Any, bz: Any, vx: Any, vz: Any) -> tuple[Any, Any]:
        """The law's offset and its rate along the flight: (offset [rad], rate [rad/s])."""
        raise NotImplementedError

    def target_angle(self, position: Any, velocity: Any) -> tuple[Any, Any]:
        """The law's offset and its rate along the flight: (offset [rad], rate [rad/s])."""
        maths, (bx, bz) = split(position, 2)
        _, (vx, vz) = split(velocity, 2)
        return self._target_angle(maths, bx, bz, vx, vz)

    def impact_angle_along_flight(self, position: Any, velocity: Any) -> np.ndarray | None:
        """The angle where the ball meets the bar along the current flight, P(t).

        The gap θ_b - θ_r equals (1 + k)(θ_b(t) - P(t)), so with 1 + k > 0 the impact is the first
        descending crossing of θ_b with P. Returns ascending polynomial coefficients in the time
        t [s] from now, or ``None`` when k(w) is outside (-1, 1) (the mirror law breaks down).
        """
        raise NotImplementedError

    def angle(self, position: Any, velocity: Any) -> Any:
        """The law's bar angle θ_r [rad], unclipped."""
        maths, (bx, bz) = split(position, 2)
        _, (vx, vz) = split(velocity, 2)
        return self._reference(maths, bx, bz, vx, vz)[0]

    def reference(self, ball_position: Any, ball_velocity: Any) -> JointReference:
        """θ_r and its first two time derivatives along the free flight, clipped to the limits;
        ball states ``(..., 2)``, arrays ``(..., 1)`` [rad, rad/s, rad/s²]."""
        maths, (bx, bz) = split(ball_position, 2)
        _, (vx, vz) = split(ball_velocity, 2)
        angle, rate, acceleration = self._clipped(maths, *self._reference(maths, bx, bz, vx, vz))
        return JointReference(joined(maths, (angle,)), joined(maths, (rate,)),
                              joined(maths, (acceleration,)))

    def reference_floats(self, ball_position: Sequence[float], ball_velocity: Sequence[float]
                         ) -> tuple[list[float], list[float]]:
        """:meth:`reference`'s angle and rate for one ball state ``(2,)`` in plain floats
        [m, m/s]: new lists ``(1,)`` [rad, rad/s] (the servo tick's path)."""
        bx, bz = ball_position
        vx, vz = ball_velocity
        angle, rate, _ = self._clipped(SCALAR, *self._reference(SCALAR, bx, bz, vx, vz))
        return [angle], [rate]

    def _clipped(self, maths: Maths, angle: Any, rate: Any, acceleration: Any
                 ) -> tuple[Any, Any, Any]:
        """(θ_r, its rate, its acceleration) clipped to the joint limit (zero rates there)."""
        limit = self.config.joint_limit
        if maths is SCALAR:
            if abs(angle) > limit:
                angle, rate, acceleration = math.copysign(limit, angle), 0.0, 0.0
        else:
            beyond = np.abs(angle) > limit
            angle = np.where(beyond, np.copysign(limit, angle), angle)
            rate = np.where(beyond, 0.0, rate)
            acceleration = np.where(beyond, 0.0, acceleration)
        return angle, rate, acceleration

    def _reference(self, maths: Maths, bx: Any, bz: Any, vx: Any, vz: Any
                   ) -> tuple[Any, Any, Any]:
        c = self.config
        rho2 = bx * bx + bz * bz
        # the law is singular at the pivot: never divide by less than MIN_DISTANCE²
        rho2 = max(rho2, MIN_DISTANCE**2) if maths is SCALAR else np.maximum(rho2,
                                                                            MIN_DISTANCE**2)
        theta = maths.atan2(bz, bx)
        theta_rate = (bx * vz - bz * vx) / rho2
        theta_accel = (-c.gravity * bx - 2.0 * theta_rate * (bx * vx + bz * vz)) / rho2
        k = self._gain(bz, vz)
        offset, offset_rate = self._target_angle(maths, bx, bz, vx, vz)
        # (12)/(15): θ_r = -k θ_b + offset; k and the offset's rate are constant in flight.
        return -k * theta + offset, -k * theta_rate + offset_rate, -k * theta_accel


class OriginalMirrorLaw(PlanarMirrorLaw):
    """(12): θ_r = -k(w) θ_b + l(w), l(w) = κ10 (b_x - x*) + κ11 ḃ_x."""

    name = "original"

    def _horizontal_term(self, bx: Any, vx: Any) -> Any:
        """(12): l(w) = κ10 (b_x - x*) + κ11 ḃ_x [rad]."""
        c = self.config
        return c.kappa10 * (bx - c.apex_x) + c.kappa11 * vx

    def horizontal_term(self, position: Any, velocity: Any) -> Any:
        """(12) for states ``(..., 2)`` [rad]."""
        _, (bx, _) = split(position, 2)
        _, (vx, _) = split(velocity, 2)
        return self._horizontal_term(bx, vx)

    def _target_angle(self, maths: Maths, bx: Any, bz: Any, vx: Any, vz: Any) -> tuple[Any, Any]:
        # l̇ = κ10 ḃ_x (b̈_x = 0 in flight).
        return self._horizontal_term(bx, vx), self.config.kappa10 * vx

    def impact_angle_along_flight(self, position: Any, velocity: Any) -> np.ndarray | None:
        k = float(self.gain(position, velocity))
        if not -1.0 < k < 1.0:
            return None
        # (14): θ_b (1 + k) = l(t) = l(0) + κ10 ḃ_x t.
        l0 = float(self.horizontal_term(position, velocity))
        return np.array([l0, self.config.kappa10 * float(velocity[0])]) / (1.0 + k)


class ModifiedMirrorLaw(PlanarMirrorLaw):
    """(15): θ_r = -k(w) θ_b + (1 + k(w)) φ(w̄), tan φ = λ(w̄) = κ10 (b̄_x - x*) + κ11 ḃ̄_x."""

    name = "modified"

    def _impact_slope(self, bx: Any, vx: Any, vz: Any) -> Any:
        """λ(w̄) = tan φ: the PD term at the apex w̄ = F^{t_a}(w) (17) of the current flight [-]."""
        c = self.config
        # (17): b̄_x = b_x + ḃ_x t_a, t_a = ḃ_z / γ; ḃ̄_x = ḃ_x.
        apex_x = bx + vx * vz / c.gravity
        return c.kappa10 * (apex_x - c.apex_x) + c.kappa11 * vx

    def impact_slope(self, position: Any, velocity: Any) -> Any:
        """λ(w̄) for states ``(..., 2)`` [-]."""
        _, (bx, _) = split(position, 2)
        _, (vx, vz) = split(velocity, 2)
        return self._impact_slope(bx, vx, vz)

    def _target_angle(self, maths: Maths, bx: Any, bz: Any, vx: Any, vz: Any) -> tuple[Any, Any]:
        k = self._gain(bz, vz)
        # (15): (1 + k) [g⁻¹]_1(l(w̄)), l(w̄) = (b̄_x, λ b̄_x), constant in flight.
        return (1.0 + k) * maths.atan(self._impact_slope(bx, vx, vz)), 0.0 * k

    def impact_angle_along_flight(self, position: Any, velocity: Any) -> np.ndarray | None:
        k = float(self.gain(position, velocity))
        if not -1.0 < k < 1.0:
            return None
        return np.array([math.atan(float(self.impact_slope(position, velocity)))])

    def impact_time(self, position: Any, velocity: Any) -> Crossing | None:
        """Closed-form time [s] from now to the impact, (16) solved: b_z(t) = λ b_x(t).

        The descending root of ½ γ t² - (v_z - λ v_x) t - (p_z - λ p_x) = 0 (the larger one);
        ``None`` when the flight never crosses the bar's line going down after now, or k(w) is
        outside (-1, 1).
        """
        c = self.config
        k = self.gain(position, velocity)
        if not -1.0 < k < 1.0:
            return None
        slope = self.impact_slope(position, velocity)
        px, pz = float(position[0]), float(position[1])
        vx, vz = float(velocity[0]), float(velocity[1])
        closing = vz - slope * vx  # (16): rate of b_z - λ b_x at t = 0
        height = pz - slope * px  # (16): b_z - λ b_x at t = 0 (height above the bar's line)
        discriminant = closing * closing + 2.0 * c.gravity * height
        if discriminant < 0.0:
            return None
        root = math.sqrt(discriminant)
        # Cancellation-free larger root of ½γ t² - closing t - height = 0.
        time = (closing + root) / c.gravity if closing >= 0.0 else \
            -2.0 * height / (closing - root)
        if not time > 0.0:
            return None
        bx = px + vx * time
        if bx <= 0.0:
            return None
        distance = math.hypot(bx, slope * bx)
        return Crossing(time, distance, distance <= c.bar_length)


def controller_from_params(values: Mapping[str, Any], law: str) -> PlanarMirrorLaw:
    """The registry's factory (juggler_core.registry): the ``law`` for resolved values."""
    return make_law(law, PlanarLawConfig.from_params(values))


def make_law(name: str, config: PlanarLawConfig) -> PlanarMirrorLaw:
    """The law called ``name`` (``original`` or ``modified``)."""
    if name == "original":
        return OriginalMirrorLaw(config)
    if name == "modified":
        return ModifiedMirrorLaw(config)
    raise ParameterError("law", f"'{name}' is not one of {', '.join(LAWS)}")
