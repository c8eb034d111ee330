"""The two-juggle in-process (issue 13): runs, the coupled map measured on the simulation, its
stability and its basin, for the planar and the spatial juggler (docs/two_juggle.md).

Each system module holds a :class:`TwoBallRunner` as ``BALLS[2]``, with the attributes of a
system module (``NAME``, ``LAWS``, ``PARAMS``, ``SYSTEM``, ``simulate``, ``stability``,
``basin``), so the commands run it as they run a system (``juggler sim planar --balls 2``).

Tracking: ``ideal`` is the robot on the two-ball law of the true states at every instant
(:meth:`juggler_sim.multi_ball.MultiBallWorld.advance_exact`; the observer's noise is not
used); ``servo`` is the graph's servo loop with one observer per ball
(:mod:`juggler_bringup.multi_ball_loop`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from juggler_core.elementwise import SCALAR
from juggler_core.errors import ParameterError
from juggler_core.params import ParamSpec, check_choice
from juggler_core.records import Impact, RunResult
from juggler_core.registry import TRACKINGS, System

from juggler_bringup import multi_ball_loop
from juggler_control import two_ball_map as tbm
from juggler_core import ballistics

TWO_BALL_RUN_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("basin_impacts", "int", 80, "basin: impacts (of both balls) juggled from each "
              "start", "", minimum=4, maximum=100000),
    ParamSpec("basin_tolerance", "float", 0.001, "basin: converged when both balls' last apexes "
              "are this close to their targets", "m", minimum=0.0, exclusive_minimum=True),
    ParamSpec("basin_phase_tolerance", "float", 0.01, "basin: ... and the last relative phase "
              "this close to phase_target (fraction of the period)", "", minimum=0.0,
              maximum=0.5, exclusive_minimum=True),
    ParamSpec("basin_height_span", "float", 0.15, "basin: apex height errors up to ± this (ball "
              "0 higher, ball 1 lower by the same)", "m", minimum=0.0, maximum=5.0,
              exclusive_minimum=True),
)


def relative_phases(impacts: Sequence[Impact], period: float) -> list[float | None]:
    """The relative phase at each impact [-]: ((t_1 - t_0)/P) mod 1 with t_0, t_1 the latest
    impacts of ball 0 and ball 1 so far and P ball 0's latest period (``period`` [s] until it
    has one). At an impact of ball 1 it is the fraction of the period since ball 0's impact,
    at one of ball 0 the fraction until ball 1's next if the period holds; None until both
    balls have been hit."""
    latest: dict[int, float] = {}
    previous_0: float | None = None
    phases: list[float | None] = []
    for impact in impacts:
        if impact.ball_index == 0 and 0 in latest:
            previous_0 = latest[0]
        latest[impact.ball_index] = impact.time
        if 0 not in latest or 1 not in latest:
            phases.append(None)
            continue
        cycle = latest[0] - previous_0 if previous_0 is not None else period
        phases.append(float(((latest[1] - latest[0]) / cycle) % 1.0))
    return phases


@dataclass
class TwoBallRunResult(RunResult):
    """A two-ball run: the impacts of both balls in time order (each with its ``ball_index``),
    the relative phase at each impact (:func:`relative_phases`), the target and the period."""

    phase_target: float = 0.5
    period: float = 0.0
    relative_phase: list[float | None] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        record = super().to_json()
        record.update(impacts=[impact.to_json(with_ball_index=True) for impact in self.impacts],
                      balls=2, phase_target=self.phase_target, period=self.period,
                      relative_phase=self.relative_phase)
        return record

    def summary_lines(self) -> list[str]:
        """Per ball the last apex, and the last relative phase (the sim command prints them)."""
        lines = []
        for ball in (0, 1):
            apexes = [i.apex for i in self.impacts if i.ball_index == ball]
            if apexes:
                shown = ", ".join(f"{x:.4f}" for x in apexes[-1])
                lines.append(f"ball {ball}: {len(apexes)} impacts, last apex ({shown}) m")
        phases = [p for p in self.relative_phase if p is not None]
        if phases:
            lines.append(f"relative phase: last {phases[-1]:.4f} (target "
                         f"{self.phase_target:g})")
        return lines


class TwoBallRunner:
    """A system's two-juggle, wired in-process (see the module docstring).

    Args:
        system: the two-ball registry entry (``registry.PLANAR.with_balls(2)``).
        loop_params: the runner's loop tables (observer, tick, reference input).
        apex_state: apex coordinates ``(n,)`` -> (position, velocity) of that apex.
        apex_coordinates: an Impact -> the apex coordinates ``(n,)`` of the flight after it.
    """

    def __init__(self, system: System, loop_params: tuple[ParamSpec, ...],
                 apex_state: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                 apex_coordinates: Callable[[Impact], np.ndarray]) -> None:
        self.SYSTEM = system
        self.NAME = system.name
        self.LAWS = system.laws
        self.PARAMS = system.params(loop_params, TWO_BALL_RUN_PARAMS)
        self._apex_state = apex_state
        self._apex_coordinates = apex_coordinates

    def _check(self, tracking: str, law: str) -> None:
        check_choice("tracking", tracking, TRACKINGS)
        self.SYSTEM.check_law(law)

    # -- runs -------------------------------------------------------------------------------
    def run(self, values: Mapping[str, Any], tracking: str, law: str, impacts: int | None,
            duration: float | None, seed: int, controller: Any = None,
            start: tuple[np.ndarray, np.ndarray] | None = None
            ) -> tuple[multi_ball_loop.LoopRun, Any]:
        """One run (exact ideal, or the servo loop); returns it and the controller. ``start``:
        stacked ball states to start from instead of the table's start."""
        self._check(tracking, law)
        controller = controller or self.SYSTEM.make_controller(values, law)
        self.SYSTEM.world_config(values, tracking)
        if tracking == "ideal":
            return multi_ball_loop.run_exact(self.SYSTEM, values, law, impacts, duration,
                                             controller, start)
        return multi_ball_loop.run(self.SYSTEM, values, law, impacts, duration, seed, tracking,
                                   controller, start)

    def simulate(self, values: Mapping[str, Any], tracking: str, law: str,
                 impacts: int | None, duration: float | None, seed: int) -> TwoBallRunResult:
        """The system API: a two-ball run as a :class:`TwoBallRunResult`."""
        run, controller = self.run(values, tracking, law, impacts, duration, seed)
        c = controller.config
        return TwoBallRunResult(
            system=self.NAME, params={**values, "kappa0": controller.laws[0].config.kappa0},
            impacts=run.impacts, dropped=run.dropped, reason=run.reason, duration=run.duration,
            phase_target=c.phase_target, period=c.period,
            relative_phase=relative_phases(run.impacts, c.period))

    # -- the coupled map on the simulation --------------------------------------------------
    def start_at_section(self, controller: Any, state: np.ndarray
                         ) -> tuple[float, np.ndarray, np.ndarray]:
        """Where a section state x = (w̄_0, w̄_1, d) puts the balls: a time t0 [s] (from ball
        0's apex) inside both balls' flights, before ball 0's impact, and the stacked states
        then. The middle of the interval both flights share (by their clocks)."""
        n = (len(state) - 1) // 2
        maps = tbm.ball_maps(controller)
        vertical = maps[0].vertical
        first, second, delay = state[:n], state[n:2 * n], float(state[2 * n])
        fall_0 = clock_from_apex(controller, first[vertical])
        fall_1 = clock_from_apex(controller, second[vertical])
        start = 0.5 * (max(-fall_0, delay - fall_1) + min(fall_0, delay + fall_1))
        gravity = controller.config.gravity
        p0, v0 = ballistics.flight(*self._apex_state(first), start, gravity)
        p1, v1 = ballistics.flight(*self._apex_state(second), start - delay, gravity)
        return start, np.concatenate([p0, p1]), np.concatenate([v0, v1])

    def simulated_map(self, values: Mapping[str, Any], controller: Any
                      ) -> Callable[[np.ndarray], np.ndarray]:
        """The coupled map x -> x' (two_ball_map's coordinates) measured on the exact ideal
        simulation: the balls put at their section state, juggled until ball 0's second
        impact; NaN when a ball is lost or the impacts do not alternate."""
        config = self.SYSTEM.world_config(values, "ideal")
        module = self.SYSTEM.world_factory()
        gravity = controller.config.gravity

        def step(state: np.ndarray) -> np.ndarray:
            state = np.asarray(state, dtype=float)
            nan = np.full(len(state), np.nan)
            start, positions, velocities = self.start_at_section(controller, state)
            reference = controller.reference(positions, velocities)
            try:
                world = module.make_world(config, positions, velocities, reference.position,
                                          reference.velocity)
            except ParameterError:
                return nan
            impacts: list[Impact] = []
            limit = 4.0 * controller.config.period
            while (sum(i.ball_index == 0 for i in impacts) < 2 and not world.dropped
                   and world.time < limit):
                impacts.extend(world.advance_exact(controller, limit - world.time))
            first = [i for i in impacts if i.ball_index == 0]
            if world.dropped or len(first) < 2:
                return nan
            second = [i for i in impacts if i.ball_index == 1 and i.time < first[1].time]
            if len(second) != 1 or second[0].time < first[0].time:
                return nan

            def apex_time(impact: Impact) -> float:
                return start + impact.time + impact.velocity_out[-1] / gravity

            return np.concatenate([self._apex_coordinates(first[0]),
                                   self._apex_coordinates(second[0]),
                                   [apex_time(second[0]) - apex_time(first[0])]])

        return step

    # -- analyses ---------------------------------------------------------------------------
    def stability(self, values: Mapping[str, Any], law: str, grid: int,
                  seed: int) -> dict[str, Any]:
        """Fixed point, the coupled Jacobian (closed form, and finite differences of the
        simulated map), the closed-form map against the simulation (modified laws), and the
        stable region over (κ1, κ_φ). JSON-able (``juggler stability SYSTEM --balls 2``)."""
        self._check("ideal", law)
        if grid < 3:
            raise ParameterError("grid", "must be at least 3")
        controller = self.SYSTEM.make_controller(values, law)
        point = tbm.fixed_point(controller)
        analytic = tbm.jacobian_at_fixed_point(controller)
        simulated = self.simulated_map(values, controller)
        measured = tbm.finite_difference_jacobian(simulated, point)
        eigen = np.sort_complex(np.linalg.eigvals(analytic))
        eigen_measured = np.sort_complex(np.linalg.eigvals(measured))
        vertical, rho = tbm.phase_coefficients(controller)
        roots = np.sort_complex(np.roots(tbm.phase_polynomial(vertical, rho)))
        summary: dict[str, Any] = {
            "period_s": controller.config.period,
            "fixed_apex_delay_s": float(point[-1]),
            "spectral_radius": float(np.max(np.abs(eigen))),
            "spectral_radius_finite_differences": float(np.max(np.abs(eigen_measured))),
            "phase_block_spectral_radius": float(np.max(np.abs(roots))),
            "horizontal_spectral_radius": tbm.horizontal_spectral_radius(controller),
            "jacobian_max_difference": float(np.max(np.abs(analytic - measured))),
            "vertical_eigenvalue": float(vertical),
        }
        checks: list[dict[str, Any]] = []
        if law == "modified":
            rng = np.random.default_rng(seed)
            size = len(point)
            n = (size - 1) // 2
            scale = np.r_[np.full(2 * n, 0.01), 0.02 * controller.config.period]
            worst = 0.0
            for _ in range(6):
                state = point + rng.uniform(-1.0, 1.0, size) * scale
                closed = tbm.coupled_map(controller, state)["state"]
                sim = simulated(state)
                difference = float(np.max(np.abs(closed - sim) / np.maximum(1.0, np.abs(sim))))
                worst = max(worst, difference)
                checks.append({"state": state.tolist(), "closed_form": closed.tolist(),
                               "simulation": sim.tolist(), "relative_difference": difference})
            summary["closed_form_map_max_relative_difference"] = worst
        c = controller.config
        law_config = controller.laws[0].config
        high = 1.0 / ((1.0 + law_config.restitution) * c.gravity
                      * tbm.ball_maps(controller)[0].height)
        kappa1 = np.linspace(0.0, 1.1 * high, grid)
        phase_gain = np.linspace(-0.1, 2.2 / (1.0 + law_config.restitution), grid)
        region = tbm.stability_region(controller, kappa1, phase_gain)
        boundary = 2.0 * (1.0 - tbm.phase_coefficients(controller, kappa1)[0]) \
            / (1.0 + law_config.restitution)
        panel = {
            "title": "energy gain κ1 × phase gain κ_φ (coupled map at its fixed point)",
            "x_name": "kappa1 [s²/m²]", "y_name": "phase_gain [-]",
            "x": kappa1.tolist(), "y": phase_gain.tolist(),
            "spectral_radius": region["spectral_radius"].tolist(),
            "point": [law_config.kappa1, c.phase_gain],
            "boundaries": [
                {"label": "κ_φ = 0", "x": [0.0, float(kappa1[-1])], "y": [0.0, 0.0]},
                {"label": "P(1) = 0: (1+α) κ_φ = 2 (1 - λ)", "x": kappa1.tolist(),
                 "y": np.minimum(boundary, phase_gain[-1]).tolist()},
                {"label": "vertical flip κ1 = 1/((1+α) γ H)", "x": [high, high],
                 "y": [float(phase_gain[0]), float(phase_gain[-1])]}]}
        summary["stable_fraction_of_grid"] = float(np.mean(region["spectral_radius"] < 1.0))
        # Jury's verdict against the roots, off the boundary itself (a root on |μ| = 1)
        roots_radius = tbm.phase_spectral_radius(*tbm.phase_coefficients(
            controller, kappa1[np.newaxis, :], phase_gain[:, np.newaxis]))
        clear = np.abs(roots_radius - 1.0) > 1e-9
        summary["jury_agrees_with_eigenvalues"] = bool(np.array_equal(
            region["stable"][clear], roots_radius[clear] < 1.0))
        return {
            "system": self.NAME, "balls": 2, "law": law, "stable": bool(
                summary["spectral_radius"] < 1.0),
            "fixed_point": point.tolist(),
            "jacobian": {"closed_form": analytic.tolist(),
                         "finite_difference_simulation": measured.tolist()},
            "eigenvalues": {"closed_form": [[v.real, v.imag] for v in eigen],
                            "finite_difference": [[v.real, v.imag] for v in eigen_measured],
                            "phase_polynomial_roots": [[v.real, v.imag] for v in roots]},
            "map_checks": checks, "panels": [panel], "summary": summary,
            "params": {**values, "kappa0": law_config.kappa0},
        }

    def basin(self, values: Mapping[str, Any], law: str, grid: int, tracking: str,
              seed: int) -> dict[str, Any]:
        """Which section states converge: see :func:`basin` of
        :mod:`juggler_bringup.systems._two_ball_basin`."""
        from juggler_bringup.systems import _two_ball_basin

        return _two_ball_basin.basin(self, values, law, grid, tracking, seed)


def clock_from_apex(controller: Any, height: float) -> float:
    """t̃ from an apex at ``height`` [s] (the law's clock, two_ball_law.TwoBallMirrorLaw)."""
    return float(controller.clocks(SCALAR, float(height), 0.0)[0])
