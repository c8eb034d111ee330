"""Peer benchmark: the same ball on the same paddle in MuJoCo and in this project's simulator.

The spatial juggler's paddle (0.7 m × 0.2 m, its face at the shoulder height 0.3 m) is held
level under the target; a ball is dropped from the target apex (0.8 m) and bounces until it
comes to rest. Each simulator's successive apex ratios are compared with the exact e² = α²
of the restitution law (α = 0.8 here): a ball bouncing on a still surface with coefficient
of restitution e rises to e² of its previous apex.

- MuJoCo (PyPI ``mujoco``), 1 ms steps, Euler: the ball is a 2 cm sphere, the contact soft.
  Its restitution comes from the contact's spring-damper (``solref`` in the direct
  (-stiffness, -damping) form, ``solimp`` near 1): the stiffness gives a contact of about 8
  steps, the damping is tuned in this run by bisection until the first bounce has the
  ratio e² (the best a soft contact can do: later bounces, at other speeds and with the
  contact resolved on a different part of the step grid, scatter about it).
- This project (``juggler_sim.spatial``): the ball a point, the impact an event found to
  ~1e-15 s and resolved by the restitution law (4). Two ways to run it: stepped at 1 kHz
  with the paddle held by its servo (what the ROS sim node does), and event-driven (the
  paddle still, ``advance_exact``: from impact to impact in one go).

Figures: simulated seconds per wall second of each; the apex ratios' mean, spread (std,
min, max) and worst error against e² of each; MuJoCo's raw steps per second.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np
from juggler_bringup.systems import spatial
from juggler_core.params import resolve

RESTITUTION = 0.8
DROP_HEIGHT = 0.8  # [m] world z of the drop (the target apex)
PADDLE_HEIGHT = 0.3  # [m] the paddle's face (the shoulder)
BALL_RADIUS = 0.02  # [m] MuJoCo's ball (this project's is a point)
STEP = 1e-3  # [s]
DURATION = 6.0  # [s] simulated per run
#: MuJoCo's contact: stiffness [1/s²] for a contact of ~8 steps (π/√k ≈ 8 ms).
STIFFNESS = (math.pi / 8e-3) ** 2

XML = """
<mujoco>
  <option timestep="{step}" gravity="0 0 -9.81" integrator="Euler"/>
  <default><geom solref="-{k} -{b}" solimp="0.999 0.999 0.0001 0.5 2" friction="0 0 0"
    condim="1"/></default>
  <worldbody>
    <geom name="paddle" type="box" pos="0.5 0 {paddle}" size="0.35 0.1 0.005"/>
    <body name="ball" pos="0.5 0 {drop}">
      <freejoint/>
      <geom name="ball" type="sphere" size="{radius}" mass="0.0027"/>
    </body>
  </worldbody>
</mujoco>
"""


def apex_ratios(heights: np.ndarray, rest: float) -> np.ndarray:
    """Successive apex ratios of a height trace that starts at the drop (apexes: the drop,
    then the local maxima above the rest height)."""
    rise = heights - rest
    peaks = np.flatnonzero((rise[1:-1] > rise[:-2]) & (rise[1:-1] >= rise[2:])
                           & (rise[1:-1] > 1e-3)) + 1
    apexes = np.concatenate([[DROP_HEIGHT - PADDLE_HEIGHT], rise[peaks]])
    return apexes[1:] / apexes[:-1]


def mujoco_run(damping: float, duration: float = DURATION) -> tuple[np.ndarray, float, int]:
    """(ball centre heights per step, wall seconds, steps) of one MuJoCo drop."""
    import mujoco

    rest = PADDLE_HEIGHT + 0.005 + BALL_RADIUS  # the ball's centre on the paddle's top
    model = mujoco.MjModel.from_xml_string(XML.format(
        step=STEP, k=STIFFNESS, b=damping, paddle=PADDLE_HEIGHT,
        drop=rest + DROP_HEIGHT - PADDLE_HEIGHT, radius=BALL_RADIUS))
    data = mujoco.MjData(model)
    steps = round(duration / STEP)
    heights = np.empty(steps)
    started = time.perf_counter()
    for i in range(steps):
        mujoco.mj_step(model, data)
        heights[i] = data.qpos[2]
    return heights, time.perf_counter() - started, steps


def mujoco_ratios(damping: float) -> np.ndarray:
    heights, _, _ = mujoco_run(damping, 1.5)
    return apex_ratios(heights, PADDLE_HEIGHT + 0.005 + BALL_RADIUS)


def tune_damping() -> float:
    """The contact damping [1/s] whose first bounce has the ratio e² (bisection)."""
    target = RESTITUTION**2
    low, high = 0.0, 2.0 * math.sqrt(STIFFNESS)  # critically damped at the top
    for _ in range(30):
        middle = 0.5 * (low + high)
        ratios = mujoco_ratios(middle)
        first = ratios[0] if len(ratios) else 0.0
        low, high = (middle, high) if first > target else (low, middle)
    return 0.5 * (low + high)


def project_values() -> dict:
    return resolve(spatial.PARAMS, {"restitution": RESTITUTION, "min_apex_height": 0.0,
                                    "initial_position": (0.5, 0.0, DROP_HEIGHT)})


class HeldPaddle:
    """A 'controller' holding the paddle level under the target (for ``advance_exact``)."""

    def __init__(self, pose: np.ndarray) -> None:
        self.pose = pose

    def reference(self, ball_position, ball_velocity):
        from juggler_core.joints import JointReference

        shape = (*np.shape(ball_position)[:-1], 3)
        zero = np.zeros(shape)
        return JointReference(np.broadcast_to(self.pose, shape).copy(), zero, zero)


def project_run(stepped: bool) -> tuple[list[float], float, float]:
    """(apex heights above the paddle, simulated s, wall s) of this project's drop."""
    values = project_values()
    controller = spatial.make_controller(values, "modified")
    pose = np.asarray(controller.safe_pose().position, dtype=float)
    world = spatial.SYSTEM.make_world(values, "servo" if stepped else "ideal", pose,
                                      np.zeros(3))
    apexes: list[float] = []
    count = 512
    hold = (np.tile(pose, (count, 1)), np.zeros((count, 3)), np.zeros((count, 3)))
    held = HeldPaddle(pose)
    started = time.perf_counter()
    while world.time < DURATION and not world.dropped:
        if stepped:
            world.step_many(*hold)
        else:
            world.advance_exact(held, DURATION - world.time)
        apexes.extend(i.apex[2] - PADDLE_HEIGHT for i in world.impacts)
    return apexes, world.time, time.perf_counter() - started


def spread(ratios: np.ndarray, prefix: str) -> dict[str, float]:
    exact = RESTITUTION**2
    return {f"{prefix}_apex_ratio_mean": float(np.mean(ratios)),
            f"{prefix}_apex_ratio_std_percent": float(100 * np.std(ratios) / np.mean(ratios)),
            f"{prefix}_apex_ratio_min": float(np.min(ratios)),
            f"{prefix}_apex_ratio_max": float(np.max(ratios)),
            f"{prefix}_apex_ratio_max_error_vs_e2": float(np.max(np.abs(ratios - exact))),
            f"{prefix}_bounces": len(ratios) + 1}


def run() -> dict:
    import mujoco

    figures: dict = {"exact_apex_ratio_e2": RESTITUTION**2, "mujoco_version": mujoco.__version__,
                     "machine_load_1min_at_start": os.getloadavg()[0]}
    damping = tune_damping()
    figures["mujoco_contact_stiffness_per_s2"] = STIFFNESS
    figures["mujoco_contact_damping_per_s"] = damping
    rates, ratios = [], None
    for _ in range(3):
        heights, wall, steps = mujoco_run(damping)
        rates.append(steps / wall)
        ratios = apex_ratios(heights, PADDLE_HEIGHT + 0.005 + BALL_RADIUS)
    figures["mujoco_steps_per_s"] = float(np.median(rates))
    figures["mujoco_sim_s_per_wall_s"] = float(np.median(rates)) * STEP
    # the bounces while the ball still rises 1 cm, where the 1 ms steps resolve the contact
    figures.update(spread(ratios[:12], "mujoco"))
    for stepped, name in ((True, "project_1khz"), (False, "project_event")):
        speeds, apexes = [], []
        for _ in range(3):
            apexes, simulated, wall = project_run(stepped)
            speeds.append(simulated / wall)
        figures[f"{name}_sim_s_per_wall_s"] = float(np.median(speeds))
        heights = np.array([DROP_HEIGHT - PADDLE_HEIGHT, *apexes])
        ratios = heights[1:13] / heights[:12]
        figures.update(spread(ratios, name))
    figures["machine_load_1min_at_end"] = os.getloadavg()[0]
    return figures


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:<48} {value:.6g}" if isinstance(value, float) else f"{key:<48} {value}")
