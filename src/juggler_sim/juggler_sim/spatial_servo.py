"""The joint servo of :mod:`juggler_sim.servo`, run over many periods at once (spatial arm).

:class:`~juggler_sim.servo.JointServo` commands one period at a time; the spatial world
advances up to hundreds of periods between impacts, so it runs the same recursion here:
vectorised while the servo is linear (no effort or velocity limit reached), and as the exact
scalar loop from the first saturated period on. The shoulder (joint 1) carries the gravity
load -``shoulder_torque`` cos q1 [N·m], evaluated at each period's start and compensated.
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


def servo_periods(config: ServoConfig, joint_position: ArrayLike, joint_velocity: ArrayLike,
              position: FloatArray, velocity: FloatArray, acceleration: FloatArray,
              shoulder_torque: float) -> Periods:
    """The recursion of :class:`JointServo` over ``m`` periods, vectorised.

    Unsaturated, each joint is the linear system x' = A x + B u with x = (q, q̇),
    u = q̈_ref + ω² q_ref + 2ζω q̇_ref (the load is compensated exactly), so both q and q̇
    follow a second-order recurrence (Cayley-Hamilton) run by ``lfilter`` with the
    initial state in its delay line. From the first period that saturates (effort or
    velocity limit) on, the exact scalar loop takes over.

    Returns per period the joint position and velocity at its start, the held
    acceleration, the effort and whether the servo saturated, shapes ``(m, 3)``/``(m,)``.
    """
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
    loads[:, 1] = -shoulder_torque * np.cos(starts[:, 1])
    efforts = np.asarray(cfg.inertia, dtype=float) * accels - loads
    saturated = (np.any(np.abs(efforts) > np.asarray(cfg.effort_limit), axis=-1)
                 | np.any(np.abs(rates + accels * dt) > np.asarray(cfg.velocity_limit),
                          axis=-1))
    first = np.flatnonzero(saturated)
    if len(first):
        k = int(first[0])
        tail = servo_loop(cfg, starts[k], rates[k], position[k:], velocity[k:],
                          acceleration[k:], shoulder_torque)
        for whole, part in zip((starts, rates, accels, efforts, saturated), tail,
                               strict=True):
            whole[k:] = part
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
    starts = [[0.0, 0.0, 0.0] for _ in range(count)]
    rates = [[0.0, 0.0, 0.0] for _ in range(count)]
    accels = [[0.0, 0.0, 0.0] for _ in range(count)]
    efforts = [[0.0, 0.0, 0.0] for _ in range(count)]
    saturated = [False] * count
    cos = math.cos
    for k in range(count):
        loads = (0.0, -shoulder_torque * cos(q[1]), 0.0)
        rq, rw, ra = ref_q[k], ref_w[k], ref_a[k]
        start, rate, accel, effort = starts[k], rates[k], accels[k], efforts[k]
        flag = False
        for j in range(3):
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
