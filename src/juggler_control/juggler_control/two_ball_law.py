"""The two-juggle's mirror law: one robot, two balls, their relative phase regulated.

Derived in docs/two_juggle.md. Ball i (state w_i = (b_i, ḃ_i), i = 0, 1) has its own target apex
(planar: ``ball_apex_x``; spatial: ``ball_apex_azimuth``) and the system's one-ball mirror law
m_i (planar (12)/(15), spatial (13) and its solvable form) with the gain

    k_i = κ0 + κ1 (η* - η_i) + s_i κ_φ sat(e),   s_0 = +1, s_1 = -1                       (5')

where e is the error of the balls' relative phase. The robot follows one reference,

    r = (1 - σ) m_0(w_0) + σ m_1(w_1),   σ ∈ [0, 1] the attention on ball 1.

**Clocks.** Each ball's time to reach the level where it is hit at the fixed point (planar: the
pivot's, z = 0; spatial: the shoulder's, z = S_z) and the time since it left it, along its
free flight (3):

    t̃_i = (ḃ_z + √(ḃ_z² + 2 γ (b_z - z_hit)))/γ,   ẽ_i = (√(...) - ḃ_z)/γ

Both are exact clocks of the flight: t̃ falls and ẽ grows at 1 s/s (the root √(...) is the
ball's energy, constant in flight), and they jump only at impacts.

**Phase.** The relative phase estimate is φ̂ = ((t̃_1 - t̃_0)/T) mod 1, T the common period at
the fixed point (juggler_core.physics.bounce_period): at an impact of ball 0 it is the fraction
of the period until the next impact of ball 1 (``phase_target`` φ* is that fraction's target).
e = wrap(φ̂ - φ*) into [-½, ½), saturated at ``phase_error_limit``. A ball that is late (e > 0)
is hit softer (k_1 lower: a lower, shorter flight), the other harder. e is constant during a
flight of both balls; it changes when either ball is hit, at times when the other ball's
attention is 0 (below), so no reference jumps by it.

**Attention.** The ball hit next, n, is the one with the smaller t̃ (the order changes only at
impacts: t̃_0 - t̃_1 is constant in flight); p is the other one. π = ẽ_p/(ẽ_p + t̃_n) ∈ [0, 1] is
the fraction of the interval between p's impact and n's impact gone by; it grows linearly
(π̇ = 1/(ẽ_p + t̃_n), π̈ = 0). The attention on n is the quintic smooth step S(x) =
10x³ - 15x⁴ + 6x⁵ of x = (π - ``blend_start``)/(``blend_end`` - ``blend_start``) clipped into
[0, 1]: exactly 0 after p's impact, exactly 1 before n's, C² in between. At n's impact π = 1
and, after it, the roles swap with π = 0: σ is continuous through every impact. Each ball is
therefore hit by its own one-ball law exactly (its attention is 1 on a window before its
impact), so each law keeps its impact condition: the modified laws their solvable time of
flight (16).

The reference's velocity and acceleration are its time derivatives along the free flight of
both balls, with the blend's: ṙ = ṁ_0 + σ(ṁ_1 - ṁ_0) + σ̇ (m_1 - m_0), and so on.

States are stacked: ``(..., 2 d)`` (ball 0's components, then ball 1's), vertical last in each.
One state runs in plain floats and numpy only where it must (the servo tick), batches in numpy.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
from juggler_core.elementwise import ARRAY, SCALAR, Maths, split
from juggler_core.errors import ParameterError
from juggler_core.joints import JointReference
from juggler_core.params import ParamSpec
from numpy.typing import NDArray

from juggler_control import planar_law, spatial_law
from juggler_core import physics

FloatArray = NDArray[np.float64]
BALLS = 2

TWO_BALL_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("phase_target", "float", 0.5, "relative phase φ*: the fraction of the common "
              "period from an impact of ball 0 to the next impact of ball 1", "",
              minimum=0.05, maximum=0.95),
    ParamSpec("phase_gain", "float", 0.2, "κ_φ: mirror gain added to ball 0 and taken from "
              "ball 1 per unit phase error (> 0 regulates the phase)", "", minimum=-5.0,
              maximum=5.0),
    ParamSpec("phase_error_limit", "float", 0.25, "the phase error used is saturated at ± this "
              "fraction of the period", "", minimum=0.0, maximum=0.5, exclusive_minimum=True),
    ParamSpec("blend_start", "float", 0.2, "the attention moves to the ball hit next from this "
              "fraction of the interval between two impacts", "", minimum=0.0, maximum=1.0),
    ParamSpec("blend_end", "float", 0.7, "... and is on it from this fraction on", "",
              minimum=0.0, maximum=1.0),
)


@dataclass(frozen=True)
class TwoBallConfig:
    """The two-ball law's own constants.

    Attributes:
        phase_target: φ* [-]; phase_gain: κ_φ [-]; phase_error_limit: [-] (fractions of the
            period).
        blend_start, blend_end: the attention's move, fractions of an inter-impact interval.
        period: T, the orbits' common period at the fixed point [s].
        hit_level: z_hit, the height of the impacts at the fixed point [m] (system frame).
        gravity: γ [m/s²].
    """

    phase_target: float
    phase_gain: float
    phase_error_limit: float
    blend_start: float
    blend_end: float
    period: float
    hit_level: float
    gravity: float

    @classmethod
    def from_params(cls, values: Mapping[str, Any], hit_level: float, fixed_height: float,
                    gravity: float) -> TwoBallConfig:
        """From resolved values; ``fixed_height`` [m] is the fixed point's apex above
        ``hit_level``.

        Raises:
            ParameterError: ``blend_end`` not after ``blend_start``.
        """
        start, end = float(values["blend_start"]), float(values["blend_end"])
        if not end > start:
            raise ParameterError("blend_end", f"{end:g} must be larger than blend_start "
                                 f"({start:g})")
        return cls(phase_target=float(values["phase_target"]),
                   phase_gain=float(values["phase_gain"]),
                   phase_error_limit=float(values["phase_error_limit"]),
                   blend_start=start, blend_end=end,
                   period=physics.bounce_period(fixed_height, gravity), hit_level=hit_level,
                   gravity=gravity)


def fixed_height(target: float, kappa0: float, kappa1: float, restitution: float,
                 gravity: float) -> float:
    """The fixed point's apex above the hit level [m]: H* + (κ0 - κ0ⁿ)/(κ1 γ), κ0ⁿ the nominal
    (1 - α)/(1 + α) (docs/line_juggler.md); H* = ``target`` when κ0 is nominal or κ1 = 0."""
    offset = kappa0 - physics.default_kappa0(restitution)
    if kappa1 == 0.0 or abs(offset) < 1e-15:
        return target
    height = target + offset / (kappa1 * gravity)
    return height if height > 0.0 else target


class _GainOffset:
    """Mixed into a one-ball law: its mirror gain k(w) (5) plus ``gain_offset`` [-] (the phase
    term of (5'), a float or an array broadcasting with the states)."""

    gain_offset: Any = 0.0

    def _gain(self, *components: Any) -> Any:
        return super()._gain(*components) + self.gain_offset  # type: ignore[misc]


@cache
def _with_offset(law_class: type) -> type:
    return type(f"{law_class.__name__}WithGainOffset", (_GainOffset, law_class), {})


def with_gain_offset(law: Any) -> Any:
    """A copy of the one-ball ``law`` whose gain takes :class:`_GainOffset`'s offset."""
    return _with_offset(type(law))(law.config)


def smooth_step(x: Any, maths: Maths) -> tuple[Any, Any, Any]:
    """S(x) = 10x³ - 15x⁴ + 6x⁵ of x clipped into [0, 1], and S', S'' (zero outside)."""
    x = min(max(x, 0.0), 1.0) if maths is SCALAR else np.clip(x, 0.0, 1.0)
    step = x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
    slope = 30.0 * x * x * (1.0 - x) * (1.0 - x)
    curvature = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    return step, slope, curvature


class TwoBallMirrorLaw:
    """The two-juggle's law as a controller (juggler_control.controller.Controller) on the
    stacked state ``(..., 2 d)`` (see the module docstring).

    Attributes:
        name: the one-ball law both balls use (``original`` or ``modified``).
        laws: the two one-ball laws (each with its own target, gains shared).
        config: :class:`TwoBallConfig`.
        balls: 2; dimension: d, the components of one ball's vectors.
    """

    balls = BALLS

    def __init__(self, laws: tuple[Any, Any], config: TwoBallConfig,
                 safe: JointReference) -> None:
        self.laws = tuple(with_gain_offset(law) for law in laws)
        self.config = config
        self.name = laws[0].name
        self.joint_names = laws[0].joint_names
        self.dimension = 2 if isinstance(laws[0], planar_law.PlanarMirrorLaw) else 3
        self._safe = safe

    @property
    def joint_limits(self) -> tuple[FloatArray, FloatArray]:
        return self.laws[0].joint_limits

    @property
    def gravity(self) -> float:
        return self.config.gravity

    def safe_pose(self) -> JointReference:
        """Where the robot waits (between the two targets), at rest."""
        return self._safe

    # -- the equations, on components (floats or arrays) ---------------------------------
    def clocks(self, maths: Maths, height: Any, vertical_velocity: Any) -> tuple[Any, Any]:
        """(t̃, ẽ) [s]: the time to the hit level and since leaving it along the flight."""
        c = self.config
        squared = vertical_velocity * vertical_velocity + 2.0 * c.gravity * (height
                                                                              - c.hit_level)
        if maths is SCALAR:
            root = math.sqrt(squared) if squared > 0.0 else 0.0
        else:
            root = np.sqrt(np.maximum(squared, 0.0))
        to_apex = vertical_velocity / c.gravity
        return to_apex + root / c.gravity, root / c.gravity - to_apex

    def phase_from_clocks(self, to_level_0: Any, to_level_1: Any) -> Any:
        """φ̂ = ((t̃_1 - t̃_0)/T) mod 1 [-]."""
        return ((to_level_1 - to_level_0) / self.config.period) % 1.0

    def phase_error(self, maths: Maths, phase: Any) -> Any:
        """sat(wrap(φ̂ - φ*)) [-]: wrapped into [-½, ½), saturated at ± phase_error_limit."""
        c = self.config
        error = (phase - c.phase_target + 0.5) % 1.0 - 0.5
        limit = c.phase_error_limit
        if maths is SCALAR:
            return min(max(error, -limit), limit)
        return np.clip(error, -limit, limit)

    def attention(self, maths: Maths, clocks_0: tuple[Any, Any], clocks_1: tuple[Any, Any]
                  ) -> tuple[Any, Any, Any]:
        """(σ, σ̇, σ̈): the attention on ball 1 and its time derivatives along the flight."""
        c = self.config
        (to_0, since_0), (to_1, since_1) = clocks_0, clocks_1
        width = c.blend_end - c.blend_start
        if maths is SCALAR:
            next_is_1 = to_1 < to_0
            since, to = (since_0, to_1) if next_is_1 else (since_1, to_0)
            if to <= 0.0:
                fraction, rate = 1.0, 0.0
            elif since <= 0.0:
                fraction, rate = 0.0, 0.0
            else:
                rate = 1.0 / (since + to)
                fraction = since * rate
            step, slope, curvature = smooth_step((fraction - c.blend_start) / width, SCALAR)
            sign = 1.0 if next_is_1 else -1.0
            return ((step if next_is_1 else 1.0 - step), sign * slope * rate / width,
                    sign * curvature * (rate / width) ** 2)
        next_is_1 = to_1 < to_0
        since = np.where(next_is_1, since_0, since_1)
        to = np.where(next_is_1, to_1, to_0)
        inside = (to > 0.0) & (since > 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            rate = np.where(inside, 1.0 / (since + to), 0.0)
        fraction = np.where(to <= 0.0, 1.0, np.where(inside, since * rate, 0.0))
        step, slope, curvature = smooth_step((fraction - c.blend_start) / width, ARRAY)
        sign = np.where(next_is_1, 1.0, -1.0)
        return (np.where(next_is_1, step, 1.0 - step), sign * slope * rate / width,
                sign * curvature * (rate / width) ** 2)

    def _parts(self, ball_position: Any, ball_velocity: Any) -> tuple[Any, ...]:
        """The balls' states (arrays ``(d,)`` or ``(..., d)``), the phase estimate, the gain
        offsets and the attention, from stacked states."""
        d = self.dimension
        if isinstance(ball_position, list) and isinstance(ball_velocity, list):
            maths, p, v = SCALAR, ball_position, ball_velocity  # the tick's plain floats
        else:
            maths, p = split(ball_position, 2 * d)
            _, v = split(ball_velocity, 2 * d)
        clocks_0 = self.clocks(maths, p[d - 1], v[d - 1])
        clocks_1 = self.clocks(maths, p[2 * d - 1], v[2 * d - 1])
        phase = self.phase_from_clocks(clocks_0[0], clocks_1[0])
        offset = self.config.phase_gain * self.phase_error(maths, phase)
        sigma = self.attention(maths, clocks_0, clocks_1)
        if maths is SCALAR:
            states = (list(p[:d]), list(v[:d]), list(p[d:]), list(v[d:]))
        else:
            position = np.asarray(ball_position, dtype=float)
            velocity = np.asarray(ball_velocity, dtype=float)
            states = (position[..., :d], velocity[..., :d], position[..., d:],
                      velocity[..., d:])
        return maths, states, phase, (offset, -offset), sigma

    def _ball_reference(self, index: int, position: Any, velocity: Any,
                        offset: Any) -> JointReference:
        law = self.laws[index]
        law.gain_offset = offset
        try:
            return law.reference(position, velocity)
        finally:
            law.gain_offset = 0.0

    # -- the protocol ----------------------------------------------------------------------
    def reference(self, ball_position: Any, ball_velocity: Any) -> JointReference:
        """r = (1 - σ) m_0 + σ m_1 and its first two time derivatives along the free flight
        of both balls; stacked states ``(..., 2 d)`` [m, m/s], arrays ``(..., n_joints)``."""
        maths, (p0, v0, p1, v1), _, offsets, (sigma, rate, accel) = self._parts(
            ball_position, ball_velocity)
        if maths is SCALAR and sigma == 0.0:
            return self._ball_reference(0, p0, v0, offsets[0])
        if maths is SCALAR and sigma == 1.0:
            return self._ball_reference(1, p1, v1, offsets[1])
        if maths is not SCALAR:
            return self._blend_batch(p0, v0, p1, v1, offsets, sigma, rate, accel)
        first = self._ball_reference(0, p0, v0, offsets[0])
        second = self._ball_reference(1, p1, v1, offsets[1])
        # one state: the blend in plain floats, joint by joint (the same operations as
        # _blend_batch's)
        q0, w0, a0 = (x.tolist() for x in first)
        q1, w1, a1 = (x.tolist() for x in second)
        position, velocity, acceleration = [], [], []
        for j in range(len(q0)):
            gap, gap_rate = q1[j] - q0[j], w1[j] - w0[j]
            position.append(q0[j] + sigma * gap)
            velocity.append(w0[j] + sigma * gap_rate + rate * gap)
            acceleration.append(a0[j] + sigma * (a1[j] - a0[j]) + 2.0 * rate * gap_rate
                                + accel * gap)
        return JointReference(np.array(position), np.array(velocity), np.array(acceleration))

    def _blend_batch(self, p0: FloatArray, v0: FloatArray, p1: FloatArray, v1: FloatArray,
                     offsets: tuple[Any, Any], sigma: FloatArray, rate: FloatArray,
                     accel: FloatArray) -> JointReference:
        """The blend of a batch, each ball's law evaluated only on the rows that weigh it."""
        if np.all(sigma <= 0.0):  # the whole batch on one ball: its law alone
            return self._ball_reference(0, p0, v0, offsets[0])
        if np.all(sigma >= 1.0):
            return self._ball_reference(1, p1, v1, offsets[1])
        shape = np.shape(sigma)
        rows = int(np.prod(shape))
        sigma, rate, accel = (np.reshape(x, (rows, 1)) for x in (sigma, rate, accel))
        states = [np.reshape(x, (rows, -1)) for x in (p0, v0, p1, v1)]
        offsets = [np.broadcast_to(offset, shape).reshape(rows) for offset in offsets]
        n = len(self.joint_names)
        parts = []
        for ball, used in ((0, sigma[:, 0] < 1.0), (1, sigma[:, 0] > 0.0)):
            part = [np.zeros((rows, n)) for _ in range(3)]
            if np.any(used):
                found = self._ball_reference(ball, states[2 * ball][used],
                                             states[2 * ball + 1][used], offsets[ball][used])
                for whole, value in zip(part, found, strict=True):
                    whole[used] = value
            parts.append(part)
        (q0, w0, a0), (q1, w1, a1) = parts
        gap, gap_rate = q1 - q0, w1 - w0
        # where a weight is 0 its law's rows are zeros: the blend is taken row by row
        position = np.where(sigma >= 1.0, q1, np.where(sigma <= 0.0, q0, q0 + sigma * gap))
        velocity = np.where(sigma >= 1.0, w1, np.where(
            sigma <= 0.0, w0, w0 + sigma * gap_rate + rate * gap))
        acceleration = np.where(sigma >= 1.0, a1, np.where(
            sigma <= 0.0, a0, a0 + sigma * (a1 - a0) + 2.0 * rate * gap_rate + accel * gap))
        return JointReference(*(x.reshape(*shape, n) for x in (position, velocity,
                                                               acceleration)))

    def gain(self, ball_position: Any, ball_velocity: Any) -> FloatArray:
        """(5') of each ball [-], shape ``(..., 2)``."""
        _, (p0, v0, p1, v1), _, offsets, _ = self._parts(ball_position, ball_velocity)
        gains = []
        for index, (p, v) in enumerate(((p0, v0), (p1, v1))):
            law = self.laws[index]
            law.gain_offset = offsets[index]
            try:
                gains.append(np.asarray(law.gain(p, v), dtype=float))
            finally:
                law.gain_offset = 0.0
        return np.stack(np.broadcast_arrays(*gains), axis=-1)

    def phase(self, ball_position: Any, ball_velocity: Any) -> Any:
        """φ̂ [-] of stacked states, shape ``(...)``."""
        return self._parts(ball_position, ball_velocity)[2]

    def attention_on_second(self, ball_position: Any, ball_velocity: Any) -> Any:
        """σ [-], the weight of ball 1's law in the reference, shape ``(...)``."""
        return self._parts(ball_position, ball_velocity)[4][0]


@dataclass(frozen=True)
class TwoBallLaws:
    """A system's two-ball law factory, as the registry asks for one (``LAW_PARAMS``,
    ``controller_from_params``).

    Attributes:
        LAW_PARAMS: the one-ball law's table with the per-ball target replaced by a vector of
            two, and :data:`TWO_BALL_PARAMS`.
        build: (values, law) -> :class:`TwoBallMirrorLaw`.
    """

    LAW_PARAMS: tuple[ParamSpec, ...]
    build: Callable[[Mapping[str, Any], str], TwoBallMirrorLaw]

    def controller_from_params(self, values: Mapping[str, Any], law: str) -> TwoBallMirrorLaw:
        """The registry's factory (juggler_core.registry)."""
        return self.build(values, law)


PLANAR_TARGETS = ParamSpec(
    "ball_apex_x", "vector", (0.3, 0.55), "target horizontal positions x* of the apexes of "
    "ball 0 and ball 1 (each along the bar)", "m", length=BALLS, minimum=0.0, maximum=20.0,
    exclusive_minimum=True)
SPATIAL_TARGETS = ParamSpec(
    "ball_apex_azimuth", "vector", (-0.25, 0.25), "target azimuths of the apexes of ball 0 and "
    "ball 1 (at apex_radius and apex_height)", "rad", length=BALLS, minimum=-math.pi,
    maximum=math.pi)


def _planar(values: Mapping[str, Any], law: str) -> TwoBallMirrorLaw:
    configs = [planar_law.PlanarLawConfig.from_params({**values, "apex_x": x})
               for x in values[PLANAR_TARGETS.name]]
    laws = tuple(planar_law.make_law(law, config) for config in configs)
    c = configs[0]
    height = fixed_height(c.apex_height, c.kappa0, c.kappa1, c.restitution, c.gravity)
    return TwoBallMirrorLaw(laws, TwoBallConfig.from_params(values, 0.0, height, c.gravity),
                            laws[0].safe_pose())


def _spatial(values: Mapping[str, Any], law: str) -> TwoBallMirrorLaw:
    configs = [spatial_law.SpatialLawConfig.from_params({**values, "apex_azimuth": a}, law)
               for a in values[SPATIAL_TARGETS.name]]
    laws = tuple(spatial_law.make_controller(config) for config in configs)
    c = configs[0]
    level = c.arm.shoulder_height
    height = fixed_height(c.apex_height - level, c.kappa0, c.kappa1, c.restitution,
                          c.gravity)
    azimuths = [config.apex_azimuth for config in configs]
    middle = math.atan2(sum(map(math.sin, azimuths)), sum(map(math.cos, azimuths)))
    zero = np.zeros(3)
    return TwoBallMirrorLaw(laws, TwoBallConfig.from_params(values, level, height, c.gravity),
                            JointReference(np.array([middle, 0.0, 0.0]), zero, zero))


def _without(table: tuple[ParamSpec, ...], name: str) -> tuple[ParamSpec, ...]:
    return tuple(spec for spec in table if spec.name != name)


PLANAR = TwoBallLaws((*_without(planar_law.LAW_PARAMS, "apex_x"), PLANAR_TARGETS,
                      *TWO_BALL_PARAMS), _planar)
SPATIAL = TwoBallLaws((*_without(spatial_law.LAW_PARAMS, "apex_azimuth"), SPATIAL_TARGETS,
                       *TWO_BALL_PARAMS), _spatial)
