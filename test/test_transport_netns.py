"""The graph across two "hosts": network namespaces that the test creates, joined by a veth pair
with link-local addresses (test/netns_harness.py), removed at the end whatever happens.

- UDP only (``config/fastdds/udp.xml``, no shared memory), discovery by static peers
  (``ROS_STATIC_PEERS``, no multicast): the vision node alone in one namespace, the sim,
  camera and mirror-law nodes in the other; the spatial juggler keeps the ball up for 30 s, and
  the images crossed the veth pair.
- TCP with TLS and mutual certificate verification (``juggler_bringup.transport``): a
  participant with a certificate of the project's CA receives what the other host publishes;
  one with a certificate of another CA, or with no TLS at all, receives nothing, and what it
  publishes reaches nobody.

Every process runs inside one of the two namespaces, which have no interface but their
loopback and their end of the veth pair: nothing is sent anywhere else. Their discovery range is
SUBNET because with LOCALHOST rmw_fastrtps replaces a profile's transports by its own.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from graph_harness import REPO_ROOT, Processes, domain
from netns_harness import Host, host_pair

from juggler_bringup import launcher, transport

pytestmark = pytest.mark.ros

UDP_PROFILE = REPO_ROOT / "config" / "fastdds" / "udp.xml"
PEER = str(REPO_ROOT / "test" / "dds_peer.py")
PROBE = str(REPO_ROOT / "test" / "netns_probe.py")
JUGGLE_S = 30.0


def _env(domain_id: int, profile: Path, peer: str | None = None) -> list[str]:
    settings = ["env", f"ROS_DOMAIN_ID={domain_id}", "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET",
                f"FASTRTPS_DEFAULT_PROFILES_FILE={profile}"]
    return settings + ([f"ROS_STATIC_PEERS={peer}"] if peer else [])


@pytest.mark.timeout(240)
def test_udp_only_vision_in_its_own_namespace_juggles_30_s(tmp_path):
    domain_id = domain(60)
    with host_pair() as (robot, vision_pc):
        processes = Processes(domain_id, tmp_path)
        try:
            for spec in launcher.graph_plan("spatial").nodes:
                host, other = ((vision_pc, robot) if spec.name == "vision_node"
                               else (robot, vision_pc))
                processes.start(spec.name, host.command(
                    *_env(domain_id, UDP_PROFILE, other.address), *spec.command()))
            before = vision_pc.link_bytes()
            probe = subprocess.run(
                robot.command(*_env(domain_id, UDP_PROFILE, vision_pc.address),
                              sys.executable, PROBE, str(JUGGLE_S), "90"),
                capture_output=True, text=True, timeout=160, env=processes.env)
            received = vision_pc.link_bytes()[0] - before[0]

            def logs() -> str:
                return "\n".join(f"--- {n}\n{processes.log(n)[-1500:]}"
                                 for n in processes.children) + probe.stderr[-1500:]

            assert probe.returncode == 0, logs()
            figures = json.loads(probe.stdout.strip().splitlines()[-1])
            assert figures["released"], f"no ball released\n{logs()}"
            assert figures["world"].get("balls_lost") == "0", f"{figures}\n{logs()}"
            assert figures["world"].get("ball") == "flying", figures
            assert figures["impacts_after_release"] > 20, f"{figures}\n{logs()}"
            assert abs(figures["apex_mean_m"] - 0.8) < 0.04, figures
            # The images went over the veth pair: 2 x 307 KB at 60 Hz is 37 MB/s.
            assert received > 200e6, f"only {received / 1e6:.0f} MB reached the vision host"
            for name in ("sim_node", "mirror_law_node", "vision_node", "camera_node"):
                assert processes.children[name].poll() is None, f"{name} died\n{logs()}"
        finally:
            processes.close()


def _plain_tcp(profile: str) -> str:
    """The same TCP transport without TLS (a participant that has no certificate)."""
    return re.sub(r"<tls>.*?</tls>", "", profile, flags=re.DOTALL)


def _peer(host: Host, domain_id: int, profile: str, folder: Path, name: str,
          *argv: str) -> subprocess.Popen:
    path = folder / f"{name}.xml"
    path.write_text(profile)
    log = open(folder / f"{name}.log", "w")  # noqa: SIM115 (the process owns it)
    return subprocess.Popen(host.command(*_env(domain_id, path), sys.executable, PEER, *argv),
                            stdout=subprocess.PIPE, stderr=log, text=True)


def _wait_listening(host: Host, ports: tuple[int, ...], started: dict[str, subprocess.Popen],
                    timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while True:
        sockets = subprocess.run(host.command("ss", "-Hltn"), capture_output=True, text=True,
                                 check=True).stdout
        if all(f":{port} " in sockets for port in ports):
            return
        for name, process in started.items():
            assert process.poll() is None, f"{name} ended before it listened"
        assert time.monotonic() < deadline, f"nothing listens on {ports}: {sockets}"
        time.sleep(0.1)


@pytest.mark.timeout(180)
def test_tls_links_refuse_participants_without_a_valid_certificate(tmp_path):
    good, evil = tmp_path / "certs", tmp_path / "evil_certs"
    transport.write_certificates(good, ["robot", "vision-pc"])
    transport.write_certificates(evil, ["vision-pc"])  # the same name, another CA
    domain_id = domain(61)
    window, attempt_s, attempts = "48", "14", 3
    with host_pair() as (robot, vision_pc):
        robot_peers = ((robot.address, 7410), (robot.address, 7411))
        robot_link = transport.TlsLink(good, "robot", 7410, peers=(), local_nodes=2)
        started: dict[str, subprocess.Popen] = {}
        trusted: list[str] = []
        try:
            started["publisher"] = _peer(robot, domain_id,
                                         transport.tcp_tls_profile(robot_link, 0), tmp_path,
                                         "publisher", "publish", "/chat", window, "robot")
            started["robot_listener"] = _peer(robot, domain_id,
                                              transport.tcp_tls_profile(robot_link, 1),
                                              tmp_path, "robot_listener", "listen", "/chat",
                                              window)
            _wait_listening(robot, (7410, 7411), started)
            visitors = {
                "other_ca": transport.TlsLink(evil, "vision-pc", 0, peers=robot_peers),
                "intruder": transport.TlsLink(evil, "vision-pc", 0, peers=robot_peers),
                "no_tls": transport.TlsLink(good, "vision-pc", 0, peers=robot_peers),
            }
            for name, link in visitors.items():
                profile = transport.tcp_tls_profile(link, 0)
                if name == "no_tls":
                    profile = _plain_tcp(profile)
                argv = (("publish", "/chat", "40", "intruder") if name == "intruder"
                        else ("listen", "/chat", "40"))
                started[name] = _peer(vision_pc, domain_id, profile, tmp_path, name, *argv)
            # A TCP participant that joins late is at times never matched by Fast DDS 2.14
            # (eProsima/Fast-DDS#6360; docs/hardware.md): the trusted visitor starts again,
            # while the refused ones keep trying for the whole window.
            trusted_profile = transport.tcp_tls_profile(
                transport.TlsLink(good, "vision-pc", 0, peers=robot_peers), 0)
            for attempt in range(attempts):
                process = _peer(vision_pc, domain_id, trusted_profile, tmp_path,
                                f"trusted_{attempt}", "listen", "/chat", attempt_s)
                started[f"trusted_{attempt}"] = process
                stdout, _ = process.communicate(timeout=60)
                trusted = json.loads(stdout.strip().splitlines()[-1])["received"]
                if len(trusted) > 20:
                    break
            out = {}
            for name, process in started.items():
                stdout, _ = process.communicate(timeout=60)
                out[name] = json.loads(stdout.strip().splitlines()[-1]) if stdout.strip() \
                    else {"error": (tmp_path / f"{name}.log").read_text()[-1500:]}
        finally:
            for process in started.values():
                if process.poll() is None:
                    process.kill()
                    process.wait(timeout=5)

    def texts(name: str) -> list[str]:
        assert "received" in out[name], out[name]
        return out[name]["received"]

    assert len(trusted) > 20 and all(t.startswith("robot-") for t in trusted), out
    assert texts("other_ca") == [], "a certificate of another CA was accepted"
    assert texts("no_tls") == [], "a participant without TLS received data"
    robot_heard = texts("robot_listener")
    assert len(robot_heard) > 20, "the robot's own TLS link did not work"
    assert not any(t.startswith("intruder-") for t in robot_heard), (
        "the robot accepted messages from a participant without a valid certificate")
    assert out["intruder"]["matched"] == 0, out["intruder"]
