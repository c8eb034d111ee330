"""Physical constants every juggler shares, declared once: gravity and restitution.

Each system's physics table (:mod:`juggler_core.registry`) starts from these specs; the
restitution's default differs by system (a ping-pong ball on a paddle bounces higher than a
puck on a bar), so it is made per system with :func:`restitution`.
"""

from __future__ import annotations

from dataclasses import replace

from juggler_core.params import ParamSpec

#: Largest gravity any system accepts [m/s²]: ten times the Earth's, far beyond any use.
GRAVITY_LIMIT = 100.0

GRAVITY = ParamSpec("gravity", "float", 9.81, "gravitational acceleration g (magnitude)", "m/s^2",
                    minimum=0.0, maximum=GRAVITY_LIMIT, exclusive_minimum=True)

_RESTITUTION = ParamSpec("restitution", "float", 0.7, "normal coefficient of restitution α of "
                         "ball-robot impacts (the tangential velocity is kept)", "",
                         minimum=0.0, maximum=1.0)


def restitution(default: float) -> ParamSpec:
    """The restitution spec with a system's own default α [-]."""
    return replace(_RESTITUTION, default=default)


def default_kappa0(restitution_coefficient: float) -> float:
    """κ0 = (1 - α)/(1 + α): with it α + (1 + α) κ0 = 1, so the apex map (9) fixes the target.

    The one place this is written; every law's configuration resolves an absent ``kappa0``
    with it.
    """
    return (1.0 - restitution_coefficient) / (1.0 + restitution_coefficient)


def bounce_period(height: float, gravity: float) -> float:
    """T = 2 √(2 H / γ) [s]: impact to impact of a ball that rises H [m] above the level where
    it is hit and falls back to it (time of flight (7) with ḃ⁺ = √(2 γ H)). The common
    period of the two-juggle's orbits (docs/two_juggle.md)."""
    return 2.0 * (2.0 * height / gravity) ** 0.5
