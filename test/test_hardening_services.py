"""Fuzz the parameter services of a running mirror_law_node and sim_node with hypothesis.

Both nodes (spatial, the launcher's own commands and params files) run as processes. Random
``set_parameters`` requests (declared names mostly, random names too; values of every ROS
type: booleans, integers, doubles with NaN and infinities, strings, arrays, bytes, unset)
must each be accepted or refused with a reason; an accepted value reads back; the node keeps
running; and at the end ``get_parameters`` answers every declared name (``kappa0``, unset,
included), and the values a user cannot change (read-only) are what they were.
"""

from __future__ import annotations

import math
import time
from datetime import timedelta

import pytest
from graph_harness import Probe, Processes, domain
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.parameter import Parameter

from juggler_bringup import graph_params, launcher

pytestmark = pytest.mark.ros

NODES = ("mirror_law_node", "sim_node")
TABLES = {name: graph_params.node_tables("spatial")[name].table for name in NODES}
READ_ONLY = {"mirror_law_node": ("system", "servo_rate", "servo_priority", "early_update"),
             "sim_node": ("system", "servo_priority", "cameras_enabled", "seed")}
ISSUE_CASES = {
    "sim_node": [("system", "line", "read-only"), ("cameras_enabled", False, "read-only"),
                 ("gravity", 1e308, "gravity"), ("gravity", math.nan, "gravity"),
                 ("initial_position", [0.5, 0.0, -3.0], "initial_position"),
                 ("initial_position", [1e308, 0.0, 0.8], "initial_position")],
    "mirror_law_node": [("system", "line", "read-only"), ("kappa1", 50.0, "kappa1"),
                        ("kappa0", None, "unset"), ("gravity", 1e308, "gravity")],
}
FUZZ = settings(max_examples=40, deadline=timedelta(seconds=30), derandomize=True,
                database=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                     HealthCheck.too_slow])

scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, 0.0, -1.0, 1.0, 0.5, 2.0, 1000.0]),
    st.text(max_size=10),
    st.sampled_from(["line", "planar", "spatial", "original", "modified", ""]),
    st.none(),
)
values = st.one_of(
    scalars,
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=5),
    st.lists(st.floats(min_value=-3.0, max_value=3.0), min_size=3, max_size=3),
    st.lists(st.integers(-5, 5), max_size=4),
    st.lists(st.booleans(), max_size=3),
    st.lists(st.text(max_size=4), max_size=3),
    st.lists(st.binary(min_size=1, max_size=1), min_size=1, max_size=3),
)


def plausible(spec) -> st.SearchStrategy:
    """A value of ``spec``'s ROS type inside its range (some are refused all the same: by a
    cross-check, or by being read-only), so that the fuzz reaches the nodes' own checks."""
    if spec.kind == "bool":
        return st.booleans()
    if spec.kind == "str":
        return st.sampled_from(spec.choices or (spec.default or "",))
    low = -1e3 if spec.minimum is None else float(spec.minimum)
    high = 1e3 if spec.maximum is None else float(spec.maximum)
    if spec.kind == "int":
        return st.integers(math.ceil(low), math.floor(min(high, 2**62)))
    number = st.floats(low, high)
    if spec.kind == "vector":
        return st.lists(number, min_size=spec.length or 1, max_size=spec.length or 1)
    return number


@st.composite
def request_items(draw, table: dict) -> tuple[str, object]:
    """(name, value): a declared name with a plausible value, or anything at all."""
    choice = draw(st.integers(0, 3))
    if choice < 2:
        name = draw(st.sampled_from(sorted(table)))
        return name, draw(plausible(table[name]))
    name = draw(st.one_of(st.sampled_from(sorted(table)), st.text(min_size=1, max_size=12)))
    return name, draw(values)


@pytest.fixture(scope="module")
def nodes(tmp_path_factory):
    domain_id = domain(61)
    processes = Processes(domain_id, tmp_path_factory.mktemp("services"))
    probe = Probe(domain_id)
    try:
        plan = {spec.name: spec for spec in launcher.graph_plan("spatial").nodes}
        for name in NODES:
            processes.start(name, plan[name].command())
        services = {name: Services(probe, name) for name in NODES}
        for name in NODES:
            assert services[name].ready(40.0), processes.log(name)
        yield processes, services
    finally:
        probe.close()
        processes.close()


class Services:
    """One node's parameter services, through clients made once (a client per call would
    wait for discovery every time)."""

    def __init__(self, probe: Probe, node: str) -> None:
        self._clients = {kind: probe.node.create_client(srv, f"/{node}/{kind}")
                         for kind, srv in (("set_parameters", SetParameters),
                                           ("get_parameters", GetParameters),
                                           ("list_parameters", ListParameters))}

    def ready(self, timeout: float) -> bool:
        return all(c.wait_for_service(timeout_sec=timeout) for c in self._clients.values())

    def _call(self, kind: str, request, timeout: float = 10.0):
        future = self._clients[kind].call_async(request)
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.002)
        if not future.done():
            raise TimeoutError(f"{kind} did not answer within {timeout} s")
        return future.result()

    def set(self, values: dict) -> list:
        request = SetParameters.Request(parameters=[
            Parameter(name, value=value).to_parameter_msg() for name, value in values.items()])
        return list(self._call("set_parameters", request).results)

    def get(self, names: list[str]) -> list:
        response = self._call("get_parameters", GetParameters.Request(names=names))
        return [Parameter.from_parameter_msg(ParameterMsg(name=n, value=v)).value
                for n, v in zip(names, response.values, strict=True)]

    def names(self) -> list[str]:
        return list(self._call("list_parameters", ListParameters.Request()).result.names)


def _same(read, value) -> bool:
    if isinstance(value, float) or isinstance(read, float):
        return float(read) == float(value)
    if isinstance(value, list):
        return len(read) == len(value) and all(_same(a, b) for a, b in zip(read, value,
                                                                           strict=True))
    return read == value


@pytest.mark.timeout(280)
@pytest.mark.parametrize("node", NODES)
def test_random_parameter_requests_are_refused_with_a_reason_or_accepted(nodes, node):
    processes, services = nodes
    service = services[node]
    declared = sorted(TABLES[node])
    before = dict(zip(READ_ONLY[node], service.get(list(READ_ONLY[node])),
                      strict=True))
    outcomes = {"accepted": 0, "refused": 0}
    # the cases of issue 15 first: fixed at start, out of range, a start below the floor,
    # and an unset optional parameter answered with the others
    for name, value, needle in ISSUE_CASES[node]:
        result = service.set({name: value})[0]
        assert not result.successful and needle in result.reason, (name, result.reason)
    if node == "mirror_law_node":
        assert service.get(["kappa0", "kappa1"]) == [None, 0.04]

    @FUZZ
    @given(items=st.lists(request_items(TABLES[node]), min_size=1, max_size=3))
    def fuzz(items):
        request = dict(items)
        try:
            results = service.set(request)
        except (TypeError, ValueError, OverflowError):
            return  # the request cannot even be built on the client side (rclpy refuses)
        assert len(results) == len(request)
        for (name, value), result in zip(request.items(), results, strict=True):
            if result.successful:
                outcomes["accepted"] += 1
                if value is not None:
                    read = service.get([name])[0]
                    assert _same(read, value), (name, value, read)
            else:
                outcomes["refused"] += 1
                assert result.reason.strip(), f"{name} := {value!r} refused without a reason"
        assert processes.children[node].poll() is None, processes.log(node)[-3000:]

    fuzz()
    assert outcomes["accepted"] > 0 and outcomes["refused"] > 0, outcomes
    listed = set(service.names())
    assert set(declared) <= listed, set(declared) - listed
    answered = service.get(sorted(listed))  # kappa0 (unset) included
    assert len(answered) == len(listed)
    after = dict(zip(READ_ONLY[node], service.get(list(READ_ONLY[node])),
                     strict=True))
    assert after == before
    assert processes.children[node].poll() is None, processes.log(node)[-3000:]
