"""Fuzz the command line with hypothesis: one line on stderr and exit 2, or success.

``cli.main`` in-process with random flags, parameter names and values of every type (numbers
with NaN, infinities and huge magnitudes, integers, comma lists, booleans, text with
separators, newlines and unicode), random ``--config`` / ``--params`` files (YAML of random
shape, or random bytes) and random paths. Whatever comes in, the command either succeeds or
prints exactly one line on stderr and returns 2: never a traceback, never another code.

Bounded: ``sim`` always gets a short run (``--impacts`` ≤ 3 or ``--duration`` ≤ 0.5 s
simulated, when the value is a valid one), ``launch`` never starts a node (its Launcher is a
stand-in that records the plan: success means the whole configuration passed the checks),
a fixed example count, derandomized (the same examples every run), no example database.
"""

from __future__ import annotations

import math
import os
from datetime import timedelta
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from juggler_bringup import cli, launcher, systems

SYSTEMS = ("line", "planar", "spatial")
NAMES = sorted({spec.name for name in SYSTEMS for spec in systems.load(name).PARAMS}
               | {"image_width", "frame_rate", "threshold", "estimate_timeout", "seed",
                  "use_sim_time", "priority", "system", "law"})
FUZZ = settings(max_examples=150, deadline=timedelta(seconds=30), derandomize=True,
                database=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                     HealthCheck.too_slow])

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, -0.0, 1e-320]),
    st.floats(min_value=-2.0, max_value=2.0),
    st.integers(min_value=-(2**70), max_value=2**70),
)
words = st.text(alphabet=st.characters(codec="utf-8", exclude_characters="\x00"), max_size=12)


@st.composite
def value_text(draw) -> str:
    """A command-line value: a number, a list, a boolean word or random text."""
    kind = draw(st.integers(0, 4))
    if kind == 0:
        return repr(draw(numbers))
    if kind == 1:
        return ",".join(repr(x) for x in draw(st.lists(numbers, max_size=5)))
    if kind == 2:
        return draw(st.sampled_from(["true", "no", "yes", "", "[]", "[1, 2]", "original",
                                     "modified", "nan", "1e999", "0x10", "1_000"]))
    return draw(words)


SPECS = {spec.name: spec for name in SYSTEMS for spec in systems.load(name).PARAMS}


@st.composite
def in_range(draw, name: str) -> str:
    """A value of the parameter ``name`` inside its range (or its default), as text."""
    spec = SPECS.get(name)
    if spec is None or spec.kind in ("str", "bool") or spec.minimum is None:
        return str(getattr(spec, "default", "1"))
    low, high = float(spec.minimum), float(spec.maximum)
    if spec.kind == "int":
        return str(draw(st.integers(math.ceil(low), int(high))))
    number = st.floats(low, high)
    if spec.kind == "vector":
        return ",".join(repr(draw(number)) for _ in range(spec.length or 1))
    return repr(draw(number))


@st.composite
def assignment(draw) -> str:
    """Mostly a known name with a value in its range (deep checks: the law, the start, the
    world), sometimes any name with any value."""
    if draw(st.integers(0, 3)) > 0:
        name = draw(st.sampled_from(sorted(SPECS)))
        return f"{name}={draw(in_range(name))}"
    name = draw(st.one_of(st.sampled_from(NAMES), words))
    return f"{name}={draw(value_text())}"


yaml_values = st.recursive(
    st.one_of(st.none(), st.booleans(), numbers, words),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(words, children,
                                                                       max_size=4),
    max_leaves=12)


@st.composite
def params_file(draw, folder: Path) -> str:
    """A file: random bytes, a random YAML document, or a params file (flat or ROS form)
    with names of the tables (and others) and random values."""
    path = folder / f"p{draw(st.integers(0, 10**9))}.yaml"
    kind = draw(st.integers(0, 3))
    if kind == 0:
        path.write_bytes(draw(st.binary(max_size=64)))
    elif kind == 1:
        path.write_text(yaml.safe_dump(draw(yaml_values)))
    else:
        section = draw(st.dictionaries(st.one_of(st.sampled_from(NAMES), words), yaml_values,
                                       max_size=4))
        if kind == 3:
            node = draw(st.sampled_from(["/**", "sim_node", "mirror_law_node", "vision_node",
                                         "camera_node", "other_node"]))
            section = {node: {"ros__parameters": section}}
        path.write_text(yaml.safe_dump(section))
    return str(path)


def flag_value(valid: st.SearchStrategy) -> st.SearchStrategy:
    """Mostly a value the flag accepts (so that the examples get past it), else any text."""
    return st.integers(0, 9).flatmap(lambda k: valid if k < 8 else value_text())


def _check(capsys, argv: list[str]) -> None:
    capsys.readouterr()
    saved = dict(os.environ)
    try:
        code = cli.main(argv)
    finally:
        os.environ.clear()
        os.environ.update(saved)
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err, (argv, captured.err)
    event(f"exit {code}" + (f": {captured.err.split(':')[2][:30]}" if code else ""))
    if code == 0:
        return
    lines = captured.err.strip().splitlines()
    assert code == 2 and len(lines) == 1, (argv, code, captured.err)


@pytest.mark.timeout(280)
@FUZZ
@given(data=st.data())
def test_sim_with_random_flags_and_parameters(capsys, tmp_path, data):
    system = data.draw(flag_value(st.sampled_from(SYSTEMS)), label="system")
    argv = ["sim", system]
    length = data.draw(st.sampled_from(["impacts", "duration"]))
    if length == "impacts":
        argv += ["--impacts", data.draw(flag_value(st.integers(1, 3).map(str)))]
    else:
        argv += ["--duration", data.draw(flag_value(st.floats(0.01, 0.5).map(repr)))]
    for assigned in data.draw(st.lists(assignment(), max_size=3), label="set"):
        argv += ["--set", assigned]
    if data.draw(st.booleans()):
        argv += ["--seed", data.draw(flag_value(st.integers(0, 2**31).map(str)))]
    if data.draw(st.booleans()):
        argv += ["--law", data.draw(flag_value(st.sampled_from(["original", "modified"])))]
    if data.draw(st.booleans()):
        argv += ["--tracking", data.draw(flag_value(st.sampled_from(["ideal", "servo"])))]
    if data.draw(st.booleans()):
        argv += ["--config", data.draw(params_file(tmp_path))]
    if data.draw(st.booleans()):
        argv.append("--json")
    _check(capsys, argv)


class _Launcher:
    """Stands in for the Launcher: nothing is started; the run is over at once."""

    def __init__(self, nodes, env, **_kwargs) -> None:
        self.nodes = nodes

    def log(self, line: str, prefix: str = "launch") -> None:
        pass

    def request_stop(self, reason: str) -> None:
        pass

    def run(self, duration=None) -> launcher.RunOutcome:
        return launcher.RunOutcome(reason="duration")


class _Collector:
    def __init__(self, **_settings: object) -> None:  # balls, phase_target
        pass

    def close(self) -> None:
        pass

    def summary(self) -> dict:
        return {}


@pytest.mark.timeout(280)
@FUZZ
@given(data=st.data())
def test_launch_with_random_flags_and_parameters(capsys, tmp_path, monkeypatch, data):
    monkeypatch.setattr(launcher, "Launcher", _Launcher)
    monkeypatch.setattr(launcher, "SummaryCollector", _Collector)
    argv = ["launch", data.draw(flag_value(st.sampled_from(SYSTEMS)), label="system")]
    for assigned in data.draw(st.lists(assignment(), max_size=3), label="set"):
        argv += ["--set", assigned]
    choices = {
        "--law": st.sampled_from(["original", "modified"]),
        "--duration": st.floats(0.1, 100).map(repr),
        "--stop-timeout": st.floats(0.1, 10).map(repr),
        "--domain-id": st.integers(0, 101).map(str),
        "--record": st.integers(0, 10**6).map(lambda n: str(tmp_path / f"r{n}.mcap")),
        "--record-exclude": st.sampled_from(["/camera/.*", "(", "[a-", ".*"]),
        "--foxglove": st.integers(0, 70000).map(str),
        "--transport": st.sampled_from(["shm", "udp"]),
    }
    for flag, valid in choices.items():
        if data.draw(st.booleans(), label=flag):
            argv += [flag, data.draw(flag_value(valid), label=f"{flag} value")]
    if data.draw(st.booleans()):
        argv += ["--params", data.draw(params_file(tmp_path))]
    if data.draw(st.booleans()):
        argv.append("--no-sim")
    _check(capsys, argv)
