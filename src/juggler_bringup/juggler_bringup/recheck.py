"""Recheck a recorded run: the mirror-law node's own tick code, run again over the bag's inputs.

A bag of the graph holds every estimate the mirror-law node received (``/ball/state``), every
reference it published (``/joint_references``, stamped with its tick's deadline) and, for each
estimate, the first tick whose reference used it (``/mirror_law_node/estimate_used``,
sensor_msgs/TimeReference: header.stamp = that tick, time_ref = the estimate's stamp). So each
recorded tick can be run again offline, in-process, by the same code
(:class:`juggler_control.tick.ControllerTick`), with the same inputs, at the recorded tick
stamp: the estimate in effect at tick t is the one of the newest event at or before t. Same
code, same inputs, same outputs: the references must agree to round-off (1e-9), whatever the
timing of the run was. A difference means the law, its parameters or the tick code changed.

What the recheck assumes (docs/hardware.md, "Replaying a run"): the node's parameters are the
ones given (by default those the launcher passes for the system: ``config/*.yaml``); joint
states arrived throughout (the joint-state watchdog never fired); parameters were not changed
during the run.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from juggler_control.tick import ControllerTick, TickSettings
from juggler_core.errors import BagError
from juggler_core.params import known_values, load_params_file, resolve
from juggler_core.ros.cdr import CdrError, odometry_state, read_joint_state, read_time_reference

from juggler_control import control_node
from juggler_core import registry

ESTIMATES = "/ball/state"
REFERENCES = "/joint_references"
ESTIMATE_USED = f"/{control_node.NODE_NAME}/estimate_used"


@dataclass(frozen=True)
class Recheck:
    """The outcome: ticks compared, the largest differences of position [rad or m] and
    velocity [rad/s or m/s] between recorded and rechecked references, and the tick [ns] of the
    largest position difference (-1 when none was compared)."""

    ticks: int
    estimates_used: int
    max_position_difference: float
    max_velocity_difference: float
    worst_tick_ns: int


def mirror_law_values(system: str, law: str, params: tuple[str | Path, ...] = (),
                      overrides: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The mirror-law node's resolved parameters as the launcher would give them: the params
    files in the launcher's order (its node section and ``/**``), then ``overrides``."""
    from juggler_bringup import launcher

    entry = registry.get(system)
    table = registry.merge_tables(control_node.NODE_PARAMS, entry.law_params())
    merged: dict[str, Any] = {}
    for path in launcher.params_files(system, params):
        merged.update(load_params_file(path, control_node.NODE_NAME))
    merged.update({"system": system, "law": law, **(overrides or {})})
    return resolve(table, known_values(table, merged))


def _read(path: Path) -> tuple[dict[int, tuple[np.ndarray, np.ndarray]], list[tuple[int, int]],
                              list[tuple[int, tuple[str, ...], tuple, tuple]]]:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    estimates: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    used: list[tuple[int, int]] = []
    references: list[tuple[int, tuple[str, ...], tuple, tuple]] = []
    try:
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            for _schema, channel, message in reader.iter_messages(
                    topics=[ESTIMATES, REFERENCES, ESTIMATE_USED]):
                if channel.topic == ESTIMATES:
                    stamp, position, velocity = odometry_state(message.data)
                    estimates.setdefault(stamp, (position, velocity))
                elif channel.topic == REFERENCES:
                    stamp, names, position, velocity, _ = read_joint_state(message.data)
                    references.append((stamp, names, position, velocity))
                else:
                    tick, estimate, _ = read_time_reference(message.data)
                    used.append((tick, estimate))
    except FileNotFoundError:
        raise BagError(f"{path}: no such bag") from None
    except (OSError, McapError, CdrError, ValueError) as error:
        raise BagError(f"{path}: cannot be rechecked ({error})") from None
    return estimates, sorted(used), sorted(references)


def recheck(path: str | Path, values: Mapping[str, Any]) -> Recheck:
    """Run the recorded ticks of ``path`` again with the mirror-law node's ``values``.

    Raises:
        BagError: the bag cannot be read, or holds no estimate-used events or references.
    """
    path = Path(path)
    estimates, used, references = _read(path)
    if not used or not references:
        raise BagError(f"{path}: no {ESTIMATE_USED} events or no {REFERENCES}: not a bag of "
                       "the mirror-law node (or recorded before it recorded them)")
    system = registry.get(str(values["system"]))
    controller = system.make_controller(values, str(values["law"]))
    period = 1.0 / float(values["servo_rate"])
    # joint states are taken to have arrived throughout (see the module docstring)
    settings = replace(TickSettings.from_params(values, period), joint_state_timeout_ns=0)
    tick = ControllerTick(controller, settings)
    axes = np.asarray(system.axes)
    order: dict[tuple[str, ...], list[int]] = {}
    event, in_effect = 0, -1
    worst = (0.0, 0.0, -1)
    compared = 0
    for stamp, names, position, velocity in references:
        while event < len(used) and used[event][0] <= stamp:
            in_effect = used[event][1]
            event += 1
        if in_effect < 0 or in_effect not in estimates:
            continue  # before the first estimate used (nothing is published then), or lost
        if tick.estimate_stamp_ns != in_effect:
            p, v = estimates[in_effect]
            tick.estimate(in_effect, p[axes], v[axes], in_effect)
        got_p, got_v = tick.tick(stamp)
        if names not in order:
            order[names] = [names.index(name) for name in system.joint_names]
        index = order[names]
        dp = float(np.max(np.abs(got_p - np.asarray(position)[index])))
        dv = float(np.max(np.abs(got_v - np.asarray(velocity)[index])))
        compared += 1
        if dp > worst[0]:
            worst = (dp, worst[1], stamp)
        worst = (worst[0], max(worst[1], dv), worst[2])
    return Recheck(compared, len(used), worst[0], worst[1], worst[2])
