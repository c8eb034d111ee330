"""Parameters the analyses add to a system's table (leaf module: imports no system).

``juggler basin planar --set basin_impacts=80`` and the params files take these names; the
spatial juggler declares its ``basin_span``, ``basin_impacts`` and ``basin_tolerance`` in its
own table.
"""

from __future__ import annotations

from juggler_core.params import ParamSpec

#: Planar ``basin_axes`` choices: (x axis, y axis) of the start's components.
PLANAR_AXES = {"offset_velocity": ("offset", "velocity"), "offset_height": ("offset", "height")}
#: Apexes in a row within the tolerance for a start to count as converged.
SETTLED = 3

PLANAR_BASIN_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("basin_axes", "str", "offset_velocity", "basin of attraction: the grid's default "
              "axes, horizontal offset from apex_x × horizontal velocity at apex_height "
              "(offset_velocity) or × height, at rest (offset_height); --axes overrides",
              choices=tuple(PLANAR_AXES)),
    ParamSpec("basin_span", "float", 0.6, "basin: the first box reaches this far from apex_x "
              "horizontally (--range sets the box)", "m", minimum=0.0, maximum=20.0,
              exclusive_minimum=True),
    ParamSpec("basin_velocity_span", "float", 1.5, "basin: the first box reaches this "
              "horizontal speed", "m/s", minimum=0.0, maximum=20.0, exclusive_minimum=True),
    ParamSpec("basin_impacts", "int", 60, "basin: impacts juggled from each start", "",
              minimum=SETTLED, maximum=100000),
    ParamSpec("basin_tolerance", "float", 0.001, "basin: settled when the apexes are this "
              "close to the fixed point's apex", "m", minimum=0.0, exclusive_minimum=True),
)
