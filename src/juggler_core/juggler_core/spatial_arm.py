"""The spatial juggler's arm: geometry, forward kinematics, contact velocity and g⁻¹(b).

A three-revolute-joint arm (after the Yale "Bühgler"), shared by the world (juggler_sim) and
the mirror laws (juggler_control). World frame: x, y horizontal, z up, the base at the origin.

Geometry (all three joint axes meet in one point, the shoulder S = (0, 0, shoulder_height)):

- joint 0 ``yaw``: about the world z axis through the base, angle q0 = azimuth of the arm;
- joint 1 ``shoulder``: about the horizontal axis a1 = (sin q0, -cos q0, 0) through S,
  angle q1 = elevation of the arm above the horizontal (q1 > 0 lifts the arm);
- joint 2 ``roll``: about the arm's own axis u through S, angle q2 (right-handed about u).

With c_i = cos q_i, s_i = sin q_i the arm's frame is

    u = (c1 c0, c1 s0, s1)          along the arm, outwards
    e = (-s0, c0, 0)                 horizontal, towards increasing azimuth
    n0 = (-s1 c0, -s1 s0, c1)       = ∂u/∂q1, the paddle normal at zero roll
    n = c2 n0 - s2 e                 the paddle's normal (the face the ball bounces on)
    w = c2 e + s2 n0 = n × u         across the paddle, so that (u, w, n) is right-handed.

The paddle is a flat rectangle in the plane through S spanned by u and w (its face contains the
roll axis; a real paddle's thickness is taken up by the shoulder offset): it covers
``paddle_inner_radius ≤ (b - S)·u ≤ paddle_outer_radius`` along the arm and
``|(b - S)·w| ≤ paddle_width / 2`` across it. The ball is a point.

The inverse kinematic image of a ball at b is g⁻¹(b) = (azimuth, elevation, distance) of
b - S: the arm configuration (yaw, shoulder) whose axis points at the ball, and how far along
the axis the ball is. Forward kinematics of that point (:func:`axis_point`) inverts it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from juggler_core import physics
from juggler_core.elementwise import SCALAR, Maths, joined, split
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec, defaults_from

FloatArray = NDArray[np.float64]

JOINT_NAMES: tuple[str, str, str] = ("yaw", "shoulder", "roll")
#: Largest joint limit any joint may be given [rad]: two turns either way.
JOINT_RANGE = 4.0 * math.pi

#: Physical constants both the world and the mirror laws need (juggler_core.physics).
SPATIAL_PHYSICS_PARAMS: tuple[ParamSpec, ...] = (physics.GRAVITY, physics.restitution(0.8))

ARM_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("shoulder_height", "float", 0.3, "height of the shoulder S (where the yaw, "
              "shoulder and roll axes meet) above the base", "m", minimum=0.0, maximum=5.0),
    ParamSpec("paddle_inner_radius", "float", 0.15, "distance along the arm from S to the "
              "paddle's near edge", "m", minimum=0.0, maximum=5.0),
    ParamSpec("paddle_outer_radius", "float", 0.85, "distance along the arm from S to the "
              "paddle's far edge", "m", minimum=0.0, maximum=5.0, exclusive_minimum=True),
    ParamSpec("paddle_width", "float", 0.2, "the paddle's full width across the arm", "m",
              minimum=0.0, maximum=5.0, exclusive_minimum=True),
    ParamSpec("joint_lower_limit", "vector", (-2.0 * math.pi, -1.2, -0.8),
              "lower position limits (yaw, shoulder, roll)", "rad", length=3,
              minimum=-JOINT_RANGE, maximum=JOINT_RANGE),
    ParamSpec("joint_upper_limit", "vector", (2.0 * math.pi, 1.2, 0.8),
              "upper position limits (yaw, shoulder, roll)", "rad", length=3,
              minimum=-JOINT_RANGE, maximum=JOINT_RANGE),
)


@dataclass(frozen=True)
@defaults_from(ARM_PARAMS)
class ArmGeometry:
    """The arm's dimensions and joint limits.

    Attributes:
        shoulder_height: height of the shoulder S above the base [m].
        paddle_inner_radius: near edge of the paddle along the arm from S [m].
        paddle_outer_radius: far edge of the paddle along the arm from S [m].
        paddle_width: full width of the paddle across the arm [m].
        joint_lower_limit: (yaw, shoulder, roll) lower limits [rad].
        joint_upper_limit: (yaw, shoulder, roll) upper limits [rad].
    """

    shoulder_height: float
    paddle_inner_radius: float
    paddle_outer_radius: float
    paddle_width: float
    joint_lower_limit: tuple[float, float, float]
    joint_upper_limit: tuple[float, float, float]

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> ArmGeometry:
        """From resolved values (names of :data:`ARM_PARAMS`); checks their consistency.

        Raises:
            ParameterError: an empty paddle or an empty joint range.
        """
        geometry = cls(
            shoulder_height=float(values["shoulder_height"]),
            paddle_inner_radius=float(values["paddle_inner_radius"]),
            paddle_outer_radius=float(values["paddle_outer_radius"]),
            paddle_width=float(values["paddle_width"]),
            joint_lower_limit=tuple(float(v) for v in values["joint_lower_limit"]),
            joint_upper_limit=tuple(float(v) for v in values["joint_upper_limit"]),
        )
        if geometry.paddle_inner_radius >= geometry.paddle_outer_radius:
            raise ParameterError("paddle_outer_radius", "must be beyond paddle_inner_radius")
        for name, low, high in zip(JOINT_NAMES, geometry.joint_lower_limit,
                                   geometry.joint_upper_limit, strict=True):
            if low >= high:
                raise ParameterError("joint_upper_limit", f"the {name} range is empty")
        return geometry

    @property
    def shoulder(self) -> FloatArray:
        """S = (0, 0, shoulder_height), shape ``(3,)`` [m]."""
        return np.array([0.0, 0.0, self.shoulder_height])

    @property
    def lower(self) -> FloatArray:
        """Lower joint limits, shape ``(3,)`` [rad]."""
        return np.array(self.joint_lower_limit, dtype=float)

    @property
    def upper(self) -> FloatArray:
        """Upper joint limits, shape ``(3,)`` [rad]."""
        return np.array(self.joint_upper_limit, dtype=float)


class PaddleFrame(NamedTuple):
    """The paddle's frame for joint angles of shape ``(..., 3)``: each field ``(..., 3)``.

    ``origin`` is the shoulder S [m]; ``axis`` u, ``across`` w and ``normal`` n are unit
    vectors (u, w, n right-handed); the paddle's face is the plane through S spanned by u, w.
    """

    origin: FloatArray
    axis: FloatArray
    across: FloatArray
    normal: FloatArray


class PaddlePose(NamedTuple):
    """Pose of the paddle's centre for visualisation.

    ``position`` [m] shape ``(3,)``: centre of the paddle's face; ``rotation`` shape ``(3, 3)``
    with columns (u, w, n); ``orientation`` the same as a unit quaternion (x, y, z, w);
    ``length`` along the arm and ``width`` across it [m].
    """

    position: FloatArray
    rotation: FloatArray
    orientation: FloatArray
    length: float
    width: float


def _frame_axes(maths: Maths, q0: Any, q1: Any, q2: Any) -> tuple[tuple[Any, Any, Any], ...]:
    """(u, w, n): the arm's axis, across the paddle, the paddle's normal (see the module
    docstring), each as its three components, floats or arrays (juggler_core.elementwise)."""
    c0, s0 = maths.cos(q0), maths.sin(q0)
    c1, s1 = maths.cos(q1), maths.sin(q1)
    c2, s2 = maths.cos(q2), maths.sin(q2)
    zero = 0.0 * c0
    axis = (c1 * c0, c1 * s0, s1)
    lateral = (-s0, c0, zero)
    normal0 = (-s1 * c0, -s1 * s0, c1)
    # n = c2 n0 - s2 e,  w = c2 e + s2 n0
    normal = tuple(c2 * n - s2 * e for n, e in zip(normal0, lateral, strict=True))
    across = tuple(c2 * e + s2 * n for n, e in zip(normal0, lateral, strict=True))
    return axis, across, normal


def paddle_frame(joint_position: ArrayLike, geometry: ArmGeometry) -> PaddleFrame:
    """Forward kinematics of the paddle: its frame for joint angles ``(..., 3)`` [rad]."""
    maths, (q0, q1, q2) = split(joint_position, 3)
    axis, across, normal = (joined(maths, vector) for vector in _frame_axes(maths, q0, q1, q2))
    origin = np.broadcast_to(geometry.shoulder, axis.shape).copy()
    return PaddleFrame(origin, axis, across, normal)


def paddle_coordinates(point: ArrayLike, joint_position: ArrayLike,
                       geometry: ArmGeometry) -> FloatArray:
    """A point in the paddle's frame: (along u, across w, height above the face along n).

    Args:
        point: shape ``(..., 3)`` [m], world frame.
        joint_position: shape ``(..., 3)`` [rad].

    Returns:
        shape ``(..., 3)`` [m]. The third component is the gap: > 0 on the face's side.
    """
    frame = paddle_frame(joint_position, geometry)
    relative = np.asarray(point, dtype=float) - frame.origin
    return np.stack([np.sum(relative * frame.axis, axis=-1),
                     np.sum(relative * frame.across, axis=-1),
                     np.sum(relative * frame.normal, axis=-1)], axis=-1)


def paddle_gap(point: ArrayLike, joint_position: ArrayLike, geometry: ArmGeometry) -> FloatArray:
    """Height of ``point`` (..., 3) [m] above the paddle's plane along its normal, ``(...)`` [m].

    The same as ``paddle_coordinates(...)[..., 2]``, computed without the other two axes.
    """
    q = np.asarray(joint_position, dtype=float)
    relative = np.asarray(point, dtype=float) - geometry.shoulder
    c0, s0 = np.cos(q[..., 0]), np.sin(q[..., 0])
    c1, s1 = np.cos(q[..., 1]), np.sin(q[..., 1])
    c2, s2 = np.cos(q[..., 2]), np.sin(q[..., 2])
    # n = cos q2 n0 - sin q2 e
    return ((s2 * s0 - c2 * s1 * c0) * relative[..., 0]
            - (c2 * s1 * s0 + s2 * c0) * relative[..., 1] + c2 * c1 * relative[..., 2])


def paddle_gap_scalar(q0: float, q1: float, q2: float, x: float, y: float, z: float,
                      shoulder_height: float) -> float:
    """:func:`paddle_gap` for one point and one configuration, in plain floats (fast)."""
    c0, s0 = math.cos(q0), math.sin(q0)
    c1, s1 = math.cos(q1), math.sin(q1)
    c2, s2 = math.cos(q2), math.sin(q2)
    return ((s2 * s0 - c2 * s1 * c0) * x - (c2 * s1 * s0 + s2 * c0) * y
            + c2 * c1 * (z - shoulder_height))


def on_paddle(along: ArrayLike, across: ArrayLike, geometry: ArmGeometry) -> NDArray[np.bool_]:
    """Whether paddle-frame coordinates [m] lie on the paddle's rectangle."""
    along = np.asarray(along, dtype=float)
    across = np.asarray(across, dtype=float)
    return ((along >= geometry.paddle_inner_radius) & (along <= geometry.paddle_outer_radius)
            & (np.abs(across) <= 0.5 * geometry.paddle_width))


def joint_axes(joint_position: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Unit axes of the yaw, shoulder and roll joints, each ``(..., 3)``, all through S."""
    q = np.asarray(joint_position, dtype=float)
    c0, s0 = np.cos(q[..., 0]), np.sin(q[..., 0])
    c1, s1 = np.cos(q[..., 1]), np.sin(q[..., 1])
    zero = np.zeros_like(c0)
    yaw = np.stack([zero, zero, np.ones_like(c0)], axis=-1)
    shoulder = np.stack([s0, -c0, zero], axis=-1)
    roll = np.stack([c1 * c0, c1 * s0, s1], axis=-1)
    return yaw, shoulder, roll


def paddle_point_velocity(point: ArrayLike, joint_position: ArrayLike,
                          joint_velocity: ArrayLike, geometry: ArmGeometry) -> FloatArray:
    """Velocity of the paddle's material point at ``point`` from all three joint rates.

    The paddle is one rigid body turning about S with ω = q̇0 z + q̇1 a1 + q̇2 u, so
    v = ω × (point - S) (every joint axis passes through S).

    Args:
        point: shape ``(..., 3)`` [m], world frame (normally the contact point).
        joint_position: shape ``(..., 3)`` [rad]; joint_velocity: shape ``(..., 3)`` [rad/s].

    Returns:
        shape ``(..., 3)`` [m/s].
    """
    rate = np.asarray(joint_velocity, dtype=float)
    yaw, shoulder, roll = joint_axes(joint_position)
    omega = (rate[..., 0:1] * yaw + rate[..., 1:2] * shoulder + rate[..., 2:3] * roll)
    return np.cross(omega, np.asarray(point, dtype=float) - geometry.shoulder)


def ball_image(ball_position: ArrayLike, geometry: ArmGeometry) -> FloatArray:
    """The inverse kinematic image g⁻¹(b) = (azimuth, elevation, distance) of b - S.

    Args:
        ball_position: shape ``(..., 3)`` [m], world frame.

    Returns:
        shape ``(..., 3)``: azimuth atan2(p_y, p_x) [rad] in (-π, π], elevation
        atan2(p_z, √(p_x² + p_y²)) [rad] in [-π/2, π/2], distance |p| [m], p = b - S.
    """
    relative = np.asarray(ball_position, dtype=float) - geometry.shoulder
    horizontal = np.hypot(relative[..., 0], relative[..., 1])
    return np.stack([np.arctan2(relative[..., 1], relative[..., 0]),
                     np.arctan2(relative[..., 2], horizontal),
                     np.linalg.norm(relative, axis=-1)], axis=-1)


def axis_point(joint_position: ArrayLike, distance: ArrayLike, geometry: ArmGeometry) -> FloatArray:
    """Forward kinematics of the point ``distance`` [m] out along the arm's axis, ``(..., 3)``.

    ``ball_image(axis_point(q, d)) == (q0, q1, d)`` for |q1| < π/2 and q0 in (-π, π].
    """
    frame = paddle_frame(joint_position, geometry)
    return frame.origin + np.asarray(distance, dtype=float)[..., None] * frame.axis


def paddle_corners(joint_position: ArrayLike, geometry: ArmGeometry) -> FloatArray:
    """The paddle's four corners, shape ``(4, 3)`` [m] (near-left, far-left, far-right, ...),
    for one configuration ``(3,)`` [rad] (plain floats: markers and exposures, per tick)."""
    q0, q1, q2 = (float(q) for q in joint_position)
    axis, across, _ = _frame_axes(SCALAR, q0, q1, q2)
    half = 0.5 * geometry.paddle_width
    origin = (0.0, 0.0, geometry.shoulder_height)
    corners = [(geometry.paddle_inner_radius, half), (geometry.paddle_outer_radius, half),
               (geometry.paddle_outer_radius, -half), (geometry.paddle_inner_radius, -half)]
    return np.array([[o + a * u + b * w for o, u, w in zip(origin, axis, across, strict=True)]
                     for a, b in corners])


def rotation_to_quaternion(rotation: ArrayLike) -> FloatArray:
    """A rotation matrix ``(3, 3)`` as a unit quaternion (x, y, z, w) with w ≥ 0."""
    m = np.asarray(rotation, dtype=float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    quaternion = np.array(q)
    quaternion /= np.linalg.norm(quaternion)
    return -quaternion if quaternion[3] < 0.0 else quaternion


def paddle_pose(joint_position: ArrayLike, geometry: ArmGeometry) -> PaddlePose:
    """The paddle's centre and orientation for joint angles ``(3,)`` [rad]."""
    frame = paddle_frame(np.asarray(joint_position, dtype=float), geometry)
    middle = 0.5 * (geometry.paddle_inner_radius + geometry.paddle_outer_radius)
    rotation = np.column_stack([frame.axis, frame.across, frame.normal])
    return PaddlePose(position=frame.origin + middle * frame.axis, rotation=rotation,
                      orientation=rotation_to_quaternion(rotation),
                      length=geometry.paddle_outer_radius - geometry.paddle_inner_radius,
                      width=geometry.paddle_width)


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """Angle(s) wrapped into [-π, π) [rad]."""
    return np.mod(np.asarray(angle, dtype=float) + math.pi, 2.0 * math.pi) - math.pi
