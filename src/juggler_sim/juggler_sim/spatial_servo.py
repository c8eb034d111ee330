"""The joint servo of :mod:`juggler_sim.servo`, run over many periods at once (spatial arm; also
any other servo of n joints without loads, the planar bar's in juggler_sim.multi_ball).

:class:`~juggler_sim.servo.JointServo` commands one period at a time; the spatial world
advances up to hundreds of periods between impacts, so it runs the same recursion here:
vectorised while the servo is linear (no effort or velocity limit reached), and as the exact
scalar loop from a saturated period on for a stretch of periods, then vectorised again. The
shoulder (joint 1) carries the gravity load -``shoulder_torque`` cos q1 [N·m], evaluated at each
period's start and compensated.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import lfilter

from juggler_sim.servo import ServoConfig, held_effort

FloatArray = NDArray[np.float64]


class Periods(NamedTuple):
    """Per servo period, shapes ``(m, 3)`` (``saturated`` ``(m,)``): joint position [rad] and
    velocity [rad/s] at its start, held acceleration [rad/s²], effort [N·m], saturation."""

    start_position: FloatArray
    start_velocity: FloatArray
    acceleration: FloatArray
    effort: FloatArray
    saturated: NDArray[np.bool_]


#: Periods run by the exact scalar loop from a saturated one before the vectorised recursion is
#: tried again (it takes over at the first period that does not saturate).
SATURATED_STRETCH = 16


def servo_periods(config: ServoConfig, joint_position: ArrayLike, joint_velocity: ArrayLike,
              position: FloatArray, velocity: FloatArray, acceleration: FloatArray,
              shoulder_torque: float) -> Periods:
    """The recursion of :class:`JointServo` over ``m`` periods, vectorised.

    Unsaturated, each joint is the linear system x' = A x + B u with x = (q, q̇),
    u = q̈_ref + ω² q_ref + 2ζω q̇_ref (the load is compensated exactly), so both q and q̇
    follow a second-order recurrence (Cayley-Hamilton) run by ``lfilter`` with the
    initial state in its delay line. From a period that saturates (effort or velocity
    limit) on, the exact scalar loop runs for SATURATED_STRETCH periods, then the linear
    recursion again from the state it reached (and so on).

    Returns per period the joint position and velocity at its start, the held
    acceleration, the effort and whether the servo saturated, shapes ``(m, 3)``/``(m,)``.
    """
    count = len(position)
    dt = config.period
    whole = _linear_periods(config, joint_position, joint_velocity, position, velocity,
                            acceleration, shoulder_torque)
    first = np.flatnonzero(whole.saturated)
    while len(first):
        k = int(first[0])
        stop = min(count, k + SATURATED_STRETCH)
        tail = servo_loop(config, whole.start_position[k], whole.start_velocity[k],
                          position[k:stop], velocity[k:stop], acceleration[k:stop],
                          shoulder_torque)
        for array, part in zip(whole, tail, strict=True):
            array[k:stop] = part
        if stop == count:
            break
        # the joints at the end of the scalar stretch (servo_loop's own update)
        q_end = tail.start_position[-1] + tail.start_velocity[-1] * dt \
            + 0.5 * tail.acceleration[-1] * dt**2
        w_end = tail.start_velocity[-1] + tail.acceleration[-1] * dt
        rest = _linear_periods(config, q_end, w_end, position[stop:], velocity[stop:],
                               acceleration[stop:], shoulder_torque)
        for array, part in zip(whole, rest, strict=True):
            array[stop:] = part
        first = stop + np.flatnonzero(rest.saturated)
    return whole


def _linear_periods(config: ServoConfig, joint_position: ArrayLike, joint_velocity: ArrayLike,
                    position: FloatArray, velocity: FloatArray, acceleration: FloatArray,
                    shoulder_torque: float) -> Periods:
    """The linear (unsaturated) recursion over all ``m`` periods, and where it saturates."""
    cfg = config
    dt = cfg.period
    stiffness = cfg.bandwidth**2
    damping = 2.0 * cfg.damping * cfg.bandwidth
    a00, a01 = 1.0 - 0.5 * stiffness * dt**2, dt - 0.5 * damping * dt**2
    a10, a11 = -stiffness * dt, 1.0 - damping * dt
    b0, b1 = 0.5 * dt**2, dt
    trace, det = a00 + a11, a00 * a11 - a01 * a10
    q0 = np.asarray(joint_position, dtype=float)
    w0 = np.asarray(joint_velocity, dtype=float)
    drive = acceleration + stiffness * position + damping * velocity
    denominator = np.array([1.0, -trace, det])
    # x_{n+1} - tr x_n + det x_{n-1} = B u_n + (A - tr I) B u_{n-1}, state (q0, q̇0) in zi
    after_q = lfilter([b0, a01 * b1 - a11 * b0], denominator, drive, axis=0,
                      zi=np.stack([a00 * q0 + a01 * w0, -det * q0]))[0]
    after_w = lfilter([b1, a10 * b0 - a00 * b1], denominator, drive, axis=0,
                      zi=np.stack([a10 * q0 + a11 * w0, -det * w0]))[0]
    starts = np.vstack([q0, after_q[:-1]])
    rates = np.vstack([w0, after_w[:-1]])
    accels = drive - stiffness * starts - damping * rates
    loads = np.zeros_like(starts)
    if starts.shape[-1] > 1:  # the arm's shoulder (joint 1)
        loads[:, 1] = -shoulder_torque * np.cos(starts[:, 1])
    efforts = np.asarray(cfg.inertia, dtype=float) * accels - loads
    saturated = (np.any(np.abs(efforts) > np.asarray(cfg.effort_limit), axis=-1)
                 | np.any(np.abs(rates + accels * dt) > np.asarray(cfg.velocity_limit),
                          axis=-1))
    return Periods(starts, rates, accels, efforts, saturated)


def servo_loop(config: ServoConfig, joint_position: ArrayLike, joint_velocity: ArrayLike,
           position: FloatArray, velocity: FloatArray, acceleration: FloatArray,
           shoulder_torque: float) -> Periods:
    """:class:`JointServo`'s command/advance, period by period in plain floats (exact)."""
    cfg = config
    dt = cfg.period
    dt_sq = dt**2
    inertia = [float(x) for x in cfg.inertia]
    stiffness = [i * cfg.bandwidth**2 for i in inertia]
    damping = [2.0 * cfg.damping * i * cfg.bandwidth for i in inertia]
    limit = [float(x) for x in cfg.effort_limit]
    vlimit = [float(x) for x in cfg.velocity_limit]
    q = [float(x) for x in joint_position]
    w = [float(x) for x in joint_velocity]
    count = len(position)
    ref_q, ref_w, ref_a = position.tolist(), velocity.tolist(), acceleration.tolist()
    joints = len(q)
    starts = [[0.0] * joints for _ in range(count)]
    rates = [[0.0] * joints for _ in range(count)]
    accels = [[0.0] * joints for _ in range(count)]
    efforts = [[0.0] * joints for _ in range(count)]
    saturated = [False] * count
    cos = math.cos
    loads = [0.0] * joints
    for k in range(count):
        if joints > 1:  # the arm's shoulder (joint 1); a one-joint servo carries no load
            loads[1] = -shoulder_torque * cos(q[1])
        rq, rw, ra = ref_q[k], ref_w[k], ref_a[k]
        start, rate, accel, effort = starts[k], rates[k], accels[k], efforts[k]
        flag = False
        for j in range(joints):
            a, held, limited = held_effort(inertia[j], stiffness[j], damping[j], limit[j],
                                           vlimit[j], dt, q[j], w[j], rq[j], rw[j], ra[j],
                                           loads[j])
            flag = flag or limited
            start[j], rate[j], accel[j], effort[j] = q[j], w[j], a, held
            q[j] = q[j] + w[j] * dt + 0.5 * a * dt_sq
            w[j] = w[j] + a * dt
        saturated[k] = flag
    return Periods(np.array(starts), np.array(rates), np.array(accels), np.array(efforts),
                   np.array(saturated))
