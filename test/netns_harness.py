"""Network namespaces for the transport tests: two "hosts" joined by a veth pair.

:func:`host_pair` creates namespaces ``jgl<run>a`` and ``jgl<run>b`` (unique per test run),
each with its loopback up and one end of a veth pair with a link-local address
(169.254.<k>.1 and .2 /30), and removes them (and so the veth pair) when the context ends,
whatever happened. Every process a test starts in them (``ip netns exec``) can reach only the
other namespace: they have no other interface, so nothing is sent anywhere else.
"""

from __future__ import annotations

import contextlib
import os
import random
import shutil
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass

import pytest


def require_netns() -> None:
    """Skip (with the reason) when this machine cannot make network namespaces."""
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (ip netns add)")
    if shutil.which("ip") is None:
        pytest.skip("the ip command (iproute2) is not installed")


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=10)


@dataclass(frozen=True)
class Host:
    namespace: str
    address: str
    device: str

    def command(self, *argv: str) -> list[str]:
        return ["ip", "netns", "exec", self.namespace, *argv]

    def link_bytes(self) -> tuple[int, int]:
        """(received, sent) bytes of this host's veth end."""
        base = f"/sys/class/net/{self.device}/statistics"
        out = subprocess.run(self.command("cat", f"{base}/rx_bytes", f"{base}/tx_bytes"),
                             check=True, capture_output=True, text=True, timeout=10).stdout
        received, sent = (int(v) for v in out.split())
        return received, sent


@contextlib.contextmanager
def host_pair() -> Iterator[tuple[Host, Host]]:
    require_netns()
    run = f"{os.getpid() % 100000}{random.randrange(1000):03d}"
    subnet = random.randrange(1, 254)
    a = Host(f"jgl{run}a", f"169.254.{subnet}.1", f"jgl{run}va")
    b = Host(f"jgl{run}b", f"169.254.{subnet}.2", f"jgl{run}vb")
    created: list[str] = []
    try:
        for host in (a, b):
            _ip("netns", "add", host.namespace)
            created.append(host.namespace)
            _ip("-n", host.namespace, "link", "set", "lo", "up")
        _ip("link", "add", a.device, "netns", a.namespace, "type", "veth", "peer", "name",
            b.device, "netns", b.namespace)
        for host in (a, b):
            _ip("-n", host.namespace, "addr", "add", f"{host.address}/30", "dev", host.device)
            _ip("-n", host.namespace, "link", "set", host.device, "up")
        yield a, b
    finally:
        for namespace in created:  # deleting a namespace deletes its veth end, and the pair
            subprocess.run(["ip", "netns", "del", namespace], capture_output=True, timeout=10)
