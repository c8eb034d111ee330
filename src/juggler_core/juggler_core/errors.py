"""One exception hierarchy for the whole project.

Every error a user can cause (a wrong parameter, a malformed file, a missing bag) is a
``JugglerError``; command-line entry points turn it into one line on stderr and exit code 2.
"""

from __future__ import annotations


class JugglerError(Exception):
    """Base of every error the project raises on purpose."""

    exit_code = 2


class ParameterError(JugglerError, ValueError):
    """A parameter has a wrong name, type or value.

    Attributes:
        name: the parameter's name, as users spell it (``restitution``).
        reason: why the value is refused, one short clause.
    """

    def __init__(self, name: str, reason: str) -> None:
        super().__init__(f"parameter '{name}': {reason}")
        self.name = name
        self.reason = reason


class ConfigFileError(JugglerError):
    """A configuration or params file is missing or malformed."""


class BagError(JugglerError):
    """A bag file is missing, truncated, corrupt, or cannot be written."""
