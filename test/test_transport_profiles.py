"""The transport profiles and certificates without DDS (juggler_bringup.transport)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from conftest import REPO_ROOT
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from juggler_core.errors import ConfigFileError, ParameterError

from juggler_bringup import launcher, transport

NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_profile_for_each_transport(tmp_path):
    assert transport.profile_for("shm") is None
    udp = transport.profile_for("udp")
    assert udp == REPO_ROOT / "config" / "fastdds" / "udp.xml"
    root = ET.parse(udp).getroot()
    assert root.find(".//f:transport_descriptor/f:type", NS).text == "UDPv4"
    assert root.find(".//f:useBuiltinTransports", NS).text == "false"  # no shared memory
    assert int(root.find(".//f:receiveBufferSize", NS).text) >= 4 * 2**20
    assert root.find(".//f:metatrafficUnicastLocatorList/f:locator", NS) is not None
    own = tmp_path / "mine.xml"
    own.write_text("<profiles/>")
    assert transport.profile_for(str(own)) == own
    with pytest.raises(ParameterError):
        transport.profile_for("carrier-pigeon")
    with pytest.raises(ConfigFileError):
        transport.profile_for(str(tmp_path / "missing.xml"))


def test_peers_parse_and_refuse():
    assert transport.parse_peers("10.0.0.2:7410-7412, b:1") == (
        ("10.0.0.2", 7410), ("10.0.0.2", 7411), ("10.0.0.2", 7412), ("b", 1))
    for bad in ("10.0.0.2", ":7410", "h:x", "h:0"):
        with pytest.raises(ParameterError):
            transport.parse_peers(bad)


def test_certificates_chain_to_the_ca(tmp_path):
    paths = transport.write_certificates(tmp_path, ["robot", "vision-pc"])
    ca = x509.load_pem_x509_certificate(paths["ca"].read_bytes())
    for host in ("robot", "vision-pc"):
        cert = x509.load_pem_x509_certificate(paths[host].read_bytes())
        ca.public_key().verify(cert.signature, cert.tbs_certificate_bytes,
                               ec.ECDSA(cert.signature_hash_algorithm))
        assert cert.issuer == ca.subject
        names = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert names.get_values_for_type(x509.DNSName) == [host]
        assert (tmp_path / f"{host}.key").stat().st_mode & 0o077 == 0
    other = transport.write_certificates(tmp_path / "other", ["robot"])
    stranger = x509.load_pem_x509_certificate(other["robot"].read_bytes())
    with pytest.raises(Exception):  # noqa: B017 (InvalidSignature): another CA's certificate
        ca.public_key().verify(stranger.signature, stranger.tbs_certificate_bytes,
                               ec.ECDSA(stranger.signature_hash_algorithm))


def test_tcp_tls_profile_links_each_pair_once(tmp_path):
    transport.write_certificates(tmp_path, ["robot"])
    link = transport.TlsLink(tmp_path, "robot", 7410, peers=(("10.0.0.2", 7500),),
                             local_nodes=3)
    profiles = [ET.fromstring(transport.tcp_tls_profile(link, i).split("?>", 1)[1])
                for i in range(3)]
    for index, root in enumerate(profiles):
        assert root.find(".//f:type", NS).text == "TCPv4"
        assert root.find(".//f:listening_ports/f:port", NS).text == str(7410 + index)
        verify = [v.text for v in root.findall(".//f:verify_mode/f:verify", NS)]
        assert verify == ["VERIFY_PEER", "VERIFY_FAIL_IF_NO_PEER_CERT"]
        assert Path(root.find(".//f:verify_file", NS).text) == tmp_path / "ca.pem"
        peers = [(p.find("f:address", NS).text, int(p.find("f:physical_port", NS).text))
                 for p in root.findall(".//f:initialPeersList/f:locator/f:tcpv4", NS)]
        assert peers == [("127.0.0.1", 7410 + k) for k in range(index)] + [("10.0.0.2", 7500)]
    client = transport.TlsLink(tmp_path, "robot", 0, peers=(("10.0.0.1", 7410),))
    root = ET.fromstring(transport.tcp_tls_profile(client, 0).split("?>", 1)[1])
    assert root.find(".//f:listening_ports", NS) is None
    with pytest.raises(ConfigFileError):
        transport.tcp_tls_profile(transport.TlsLink(tmp_path, "nobody"), 0)


def test_launcher_gives_every_node_the_transport(tmp_path):
    plan = launcher.graph_plan("spatial", foxglove="8765")
    assert plan.nodes[-1].name == "foxglove_bridge"
    assert "address:=127.0.0.1:8765" in plan.nodes[-1].command()
    nodes = launcher.with_transport(plan.nodes, "udp", {}, tmp_path)
    for node in nodes:
        env = dict(node.env)
        assert env["FASTRTPS_DEFAULT_PROFILES_FILE"].endswith("udp.xml")
        assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    assert all(node.env == () for node in launcher.with_transport(plan.nodes, "shm", {},
                                                                  tmp_path))
    transport.write_certificates(tmp_path / "certs", ["robot"])
    env = {"JUGGLER_TLS_DIR": str(tmp_path / "certs"), "JUGGLER_TLS_HOST": "robot",
           "JUGGLER_TLS_PORT": "7600"}
    nodes = launcher.with_transport(plan.nodes, "tcp-tls", env, tmp_path / "profiles")
    files = {dict(node.env)["FASTRTPS_DEFAULT_PROFILES_FILE"] for node in nodes}
    assert len(files) == len(nodes) and all(Path(f).is_file() for f in files)
    with pytest.raises(ParameterError, match="JUGGLER_TLS_DIR"):
        launcher.with_transport(plan.nodes, "tcp-tls", {}, tmp_path)
    with pytest.raises(ParameterError, match="foxglove"):
        launcher.graph_plan("spatial", foxglove="host:port")


def test_every_process_gets_the_graph_profile_unless_it_has_one(tmp_path, monkeypatch):
    """juggler_core.ros.qos: the profile every node loads (node_main) has the large segment and
    the short shared-memory health check; a profiles file the user set is kept."""
    import os

    from juggler_core.ros import qos

    monkeypatch.delenv(qos.PROFILE_ENV, raising=False)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    path = Path(qos.use_large_data_transport())
    assert path.parent == tmp_path and os.environ[qos.PROFILE_ENV] == str(path)
    shm = ET.parse(path).getroot().find(".//f:transport_descriptor", NS)
    assert shm.find("f:type", NS).text == "SHM"
    assert int(shm.find("f:segment_size", NS).text) == qos.SHM_SEGMENT_BYTES
    timeout = int(shm.find("f:healthy_check_timeout_ms", NS).text)
    assert timeout == qos.SHM_HEALTHY_CHECK_TIMEOUT_MS < 1000  # Fast DDS's default: 333 ms waits
    mine = tmp_path / "mine.xml"
    mine.write_text("<profiles/>")
    monkeypatch.setenv(qos.PROFILE_ENV, str(mine))
    assert qos.use_large_data_transport() == str(mine)
