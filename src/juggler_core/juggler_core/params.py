"""Parameter schemas shared by every interface: the command line, params files and ROS 2.

A system declares its parameters once as a tuple of :class:`ParamSpec`. The same table
validates ``--set name=value`` on the command line, a ROS 2 params file
(``node_name: {ros__parameters: {...}}``), and becomes the ROS 2 parameter descriptors of
a node (see :mod:`juggler_core.ros.parameters`). Values come out as plain Python types:
``float``, ``int``, ``bool``, ``str`` or a ``tuple`` of floats for vectors.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from juggler_core.errors import ConfigFileError, ParameterError

ParamValue = float | int | bool | str | tuple[float, ...] | None


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its name, type, default, unit, range and meaning.

    ``kind`` is one of ``float``, ``int``, ``bool``, ``str``, ``vector``. A vector has
    ``length`` components, each within the range. A ``float`` default of ``None`` means
    "optional, derived when absent" (``kappa0`` is computed from the target apex when not
    given).
    """

    name: str
    kind: str
    default: ParamValue
    description: str
    unit: str = ""
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    choices: tuple[str, ...] = ()
    length: int | None = None

    def describe_range(self) -> str:
        low = "(" if self.exclusive_minimum else "["
        lo = "-inf" if self.minimum is None else f"{self.minimum:g}"
        hi = "inf" if self.maximum is None else f"{self.maximum:g}"
        return f"{low}{lo}, {hi}]"

    def validate(self, value: Any) -> ParamValue:
        """Convert ``value`` (a string from the command line, or a YAML value) and check it."""
        if value is None:
            if self.default is None:
                return None
            raise ParameterError(self.name, "a value is required")
        if self.kind == "str":
            text = str(value)
            if self.choices:
                check_choice(self.name, text, self.choices)
            return text
        if self.kind == "bool":
            if isinstance(value, bool):
                return value
            text = str(value).strip().lower()
            if text in ("true", "1", "yes", "on"):
                return True
            if text in ("false", "0", "no", "off"):
                return False
            raise ParameterError(self.name, f"'{value}' is not a boolean")
        if self.kind == "vector":
            items = _split_vector(value)
            numbers = tuple(self._number(item) for item in items)
            if self.length is not None and len(numbers) != self.length:
                raise ParameterError(
                    self.name, f"needs {self.length} comma-separated numbers, got {len(numbers)}"
                )
            for number in numbers:
                self._check_range(number)
            return numbers
        number = self._number(value)
        self._check_range(number)
        if self.kind == "int":
            if number != int(number):
                raise ParameterError(self.name, f"'{value}' is not an integer")
            return int(number)
        return float(number)

    def _number(self, value: Any) -> float:
        if isinstance(value, bool):
            raise ParameterError(self.name, f"'{value}' is not a number")
        try:
            number = float(value)
        except (TypeError, ValueError, OverflowError):
            raise ParameterError(self.name, f"'{value}' is not a number") from None
        if not math.isfinite(number):
            raise ParameterError(self.name, f"'{value}' is not a finite number")
        return number

    def _check_range(self, number: float) -> None:
        too_low = self.minimum is not None and (
            number <= self.minimum if self.exclusive_minimum else number < self.minimum
        )
        too_high = self.maximum is not None and number > self.maximum
        if too_low or too_high:
            unit = f" {self.unit}" if self.unit else ""
            raise ParameterError(
                self.name, f"{number:g}{unit} is outside {self.describe_range()}"
            )


def _split_vector(value: Any) -> list[Any]:
    if isinstance(value, list | tuple):
        return list(value)
    text = str(value).strip().strip("[]()")
    return [item for item in (part.strip() for part in text.split(",")) if item]


def spec_table(specs: Iterable[ParamSpec]) -> dict[str, ParamSpec]:
    """Index a tuple of specs by name (names must be unique)."""
    table: dict[str, ParamSpec] = {}
    for spec in specs:
        if spec.name in table:
            raise ValueError(f"parameter '{spec.name}' declared twice")
        table[spec.name] = spec
    return table


def check_choice(name: str, value: str, choices: Iterable[str]) -> None:
    """Refuse a ``value`` of the parameter ``name`` that is not one of ``choices``.

    Raises:
        ParameterError: ``'VALUE' is not one of A, B``, naming the parameter.
    """
    choices = tuple(choices)
    if value not in choices:
        raise ParameterError(name, f"'{value}' is not one of {', '.join(choices)}")


def known_values(specs: Iterable[ParamSpec], values: Mapping[str, Any]) -> dict[str, Any]:
    """The entries of ``values`` whose names ``specs`` declare (the others left out)."""
    known = {spec.name for spec in specs}
    return {name: value for name, value in values.items() if name in known}


def resolve(specs: Iterable[ParamSpec], *layers: Mapping[str, Any]) -> dict[str, ParamValue]:
    """Defaults, then each layer of overrides in order; every value validated.

    Raises:
        ParameterError: an unknown name or a bad value, naming the parameter.
    """
    table = spec_table(specs)
    values: dict[str, ParamValue] = {name: spec.default for name, spec in table.items()}
    for layer in layers:
        for name, value in layer.items():
            if name not in table:
                raise ParameterError(name, "unknown parameter")
            values[name] = table[name].validate(value)
    return values


def parse_assignments(assignments: Iterable[str]) -> dict[str, str]:
    """``["restitution=0.8", "initial_position=0.1,0,0.5"]`` → ``{name: text}``."""
    parsed: dict[str, str] = {}
    for assignment in assignments:
        name, sep, value = assignment.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ParameterError(assignment, "expected NAME=VALUE")
        parsed[name] = value.strip()
    return parsed


def read_params_sections(path: str | Path) -> dict[str, dict[str, Any]]:
    """A params file's sections: ``{node key: {name: value}}`` for the ROS 2 form
    ``node: {ros__parameters: {...}}`` (keys as written, ``/**`` included), ``{"": {...}}``
    for a flat mapping, ``{}`` for an empty file.

    Raises:
        ConfigFileError: a missing, unreadable or binary file, YAML that does not parse, or
            a document that is not a mapping (one line, naming the file).
    """
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise ConfigFileError(f"{path}: no such params file") from None
    except IsADirectoryError:
        raise ConfigFileError(f"{path}: is a folder, not a params file") from None
    except UnicodeDecodeError:
        raise ConfigFileError(f"{path}: not a text (UTF-8) file, not a params file") from None
    except (OSError, yaml.YAMLError, RecursionError) as error:
        first_line = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ConfigFileError(f"{path}: cannot read params file ({first_line})") from None
    if document is None:
        return {}
    if not isinstance(document, dict):
        raise ConfigFileError(f"{path}: a params file must be a mapping, not a "
                              f"{type(document).__name__}")
    sections: dict[str, dict[str, Any]] = {}
    for key, value in document.items():
        if isinstance(value, dict) and "ros__parameters" in value:
            section = value["ros__parameters"]
            if section is None:
                section = {}
            if not isinstance(section, dict):
                raise ConfigFileError(f"{path}: '{key}.ros__parameters' must be a mapping")
            sections[str(key)] = {str(name): item for name, item in section.items()}
    if not sections:
        return {"": {str(name): item for name, item in document.items()}}
    return sections


def section_applies(key: str, node_name: str) -> bool:
    """Whether the params-file section ``key`` (``/**``, ``node``, ``/ns/node``) is read by
    the node called ``node_name``."""
    name = key.lstrip("/")
    return name in ("**", node_name) or name.endswith("/" + node_name)


def load_params_file(path: str | Path, node_name: str | None = None) -> dict[str, Any]:
    """Read a params file: ROS 2 form ``node: {ros__parameters: {...}}``, or a flat mapping.

    With ``node_name`` the section of that node (or the wildcard ``/**``) is used; without,
    all ``ros__parameters`` sections are merged in file order.

    Raises:
        ConfigFileError: see :func:`read_params_sections`.
    """
    sections = read_params_sections(path)
    if "" in sections and len(sections) == 1:
        return dict(sections[""])
    merged: dict[str, Any] = {}
    for key, section in sections.items():
        if node_name is None or section_applies(key, node_name):
            merged.update(section)
    return merged


def defaults_from(specs: Iterable[ParamSpec]) -> Any:
    """A class decorator, under ``@dataclass``: the defaults of the fields named in ``specs``
    are the specs' defaults, so that a default is written once, in its table.

        @dataclass(frozen=True)
        @defaults_from(DETECTION_PARAMS)
        class DetectionConfig:
            threshold: float  # default: DETECTION_PARAMS' threshold
    """
    table = spec_table(specs)

    def decorate(cls: type) -> type:
        for name in getattr(cls, "__annotations__", {}):
            spec = table.get(name)
            if spec is not None and spec.default is not None:
                setattr(cls, name, spec.default)
        return cls

    return decorate
