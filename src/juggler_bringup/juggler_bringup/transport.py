"""The DDS transport of every node: shared memory, UDP, or TCP with TLS between hosts.

    profile_for("udp")                    # config/fastdds/udp.xml
    write_certificates(folder, ["robot", "vision-pc"])   # a CA and one certificate per host
    tcp_tls_profile(TlsLink(folder, "robot", 7410, peers=(("169.254.0.2", 7410),)), index=0)

``juggler launch --transport shm|udp|tcp-tls|FILE.xml`` points Fast DDS at a profile through
``FASTRTPS_DEFAULT_PROFILES_FILE`` for every node:

- ``shm`` (default): nothing is set; every node loads the shared-memory profile of
  :mod:`juggler_core.ros.qos` (its segment, queues and health-check timeout; rmw_fastrtps adds
  SHM + UDPv4).
- ``udp``: ``config/fastdds/udp.xml``, UDPv4 only (no shared memory), 4 MiB socket buffers.
- ``tcp-tls``: one profile per node, rendered by :func:`tcp_tls_profile`: TCPv4 with TLS only
  (no UDP, no shared memory), mutual certificate verification (``VERIFY_PEER`` +
  ``VERIFY_FAIL_IF_NO_PEER_CERT`` against the project CA). Node ``i`` listens on
  ``port + i`` and connects to this host's nodes ``0 .. i-1`` (127.0.0.1) and to every node in
  ``peers`` (the other host's ports): TCP has no multicast, every link is configured, and
  exactly one side of each pair connects (measured: when both do, Fast DDS 2.14 makes no link).
- a path: that file, as it is.

Certificates come from ``cryptography`` (:func:`write_certificates`): an EC P-256 CA and, per
host, a key and a certificate signed by it (subject and SAN = the host name), PEM files
``ca.pem``, ``<host>.pem``, ``<host>.key``.
"""

from __future__ import annotations

import datetime
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape

from juggler_core.errors import ConfigFileError, ParameterError

TRANSPORTS = ("shm", "udp", "tcp-tls")
PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
TLS_DIR_ENV = "JUGGLER_TLS_DIR"
TLS_HOST_ENV = "JUGGLER_TLS_HOST"
TLS_PORT_ENV = "JUGGLER_TLS_PORT"
TLS_PEERS_ENV = "JUGGLER_TLS_PEERS"
DEFAULT_TLS_PORT = 7410


def fastdds_dir() -> Path:
    """``config/fastdds`` of the source tree (or of the installed share folder)."""
    from juggler_bringup.launcher import config_dir

    return config_dir() / "fastdds"


def profile_for(transport: str) -> Path | None:
    """The one profile file of ``shm`` (None), ``udp`` or a path; ParameterError otherwise.
    ``tcp-tls`` profiles are per node: :func:`tcp_tls_profile`."""
    if transport == "shm":
        return None
    if transport == "udp":
        return fastdds_dir() / "udp.xml"
    if transport == "tcp-tls":
        raise ParameterError("transport", "tcp-tls profiles are rendered per node")
    path = Path(transport)
    if path.suffix != ".xml":
        raise ParameterError("transport", f"'{transport}' is not one of "
                             f"{', '.join(TRANSPORTS)} nor an .xml profile")
    if not path.is_file():
        raise ConfigFileError(f"{path}: no such Fast DDS profile")
    return path.resolve()


@dataclass(frozen=True)
class TlsLink:
    """How one host's nodes reach the others over TCP with TLS.

    Attributes:
        certificates: folder with ``ca.pem``, ``<host>.pem`` and ``<host>.key``.
        host: this host's name (which certificate its nodes present).
        port: the first listening port of this host's nodes (node ``i``: ``port + i``); 0: they
            only connect (a host that connects to the other's nodes must not listen: measured,
            when the listening host's nodes also connect back, Fast DDS 2.14 delivers nothing).
        peers: ``(address, port)`` of every node on the other hosts that this host's nodes
            connect to (the other host lists none of ours).
        local_nodes: how many nodes run on this host (their ports are peers too).
    """

    certificates: Path
    host: str
    port: int = DEFAULT_TLS_PORT
    peers: tuple[tuple[str, int], ...] = ()
    local_nodes: int = 1
    bind: tuple[str, ...] = field(default=())  # interfaces to listen on (empty: all)

    def files(self) -> dict[str, Path]:
        folder = Path(self.certificates)
        files = {"ca": folder / "ca.pem", "cert": folder / f"{self.host}.pem",
                 "key": folder / f"{self.host}.key"}
        for path in files.values():
            if not path.is_file():
                raise ConfigFileError(f"{path}: no such file (juggler certs makes them)")
        return files


def parse_peers(text: str) -> tuple[tuple[str, int], ...]:
    """``"10.0.0.2:7410,10.0.0.2:7411"`` → ``(("10.0.0.2", 7410), ("10.0.0.2", 7411))``;
    ``HOST:A-B`` is the ports A to B."""
    peers: list[tuple[str, int]] = []
    for item in filter(None, (part.strip() for part in text.split(","))):
        host, _, ports = item.rpartition(":")
        first, _, last = ports.partition("-")
        if not host or not first.isdigit() or (last and not last.isdigit()):
            raise ParameterError("peers", f"'{item}' is not HOST:PORT or HOST:FIRST-LAST")
        for port in range(int(first), int(last or first) + 1):
            if not 0 < port < 65536:
                raise ParameterError("peers", f"port {port} is outside 1..65535")
            peers.append((host, port))
    return tuple(peers)


def link_from_environment(env: Mapping[str, str], local_nodes: int) -> TlsLink:
    """The :class:`TlsLink` of ``JUGGLER_TLS_DIR``, ``JUGGLER_TLS_HOST`` (default: the host
    name), ``JUGGLER_TLS_PORT`` (default 7410) and ``JUGGLER_TLS_PEERS``."""
    folder = env.get(TLS_DIR_ENV)
    if not folder:
        raise ParameterError("transport", f"tcp-tls needs {TLS_DIR_ENV} (a folder made by "
                             "juggler certs)")
    port_text = env.get(TLS_PORT_ENV, str(DEFAULT_TLS_PORT))
    if not port_text.isdigit() or not 0 <= int(port_text) < 65536 - local_nodes:
        raise ParameterError("transport", f"{TLS_PORT_ENV}={port_text} is not a usable port")
    return TlsLink(Path(folder), env.get(TLS_HOST_ENV) or os.uname().nodename, int(port_text),
                   parse_peers(env.get(TLS_PEERS_ENV, "")), local_nodes)


def _tcp_locator(address: str, port: int) -> str:
    return (f"<locator><tcpv4><address>{escape(address)}</address>"
            f"<physical_port>{port}</physical_port></tcpv4></locator>")


def tcp_tls_profile(link: TlsLink, index: int) -> str:
    """The Fast DDS XML profile of this host's node ``index`` (see the module docstring)."""
    files = link.files()
    listen = link.port + index if link.port else 0
    # One side of each pair connects: a node to this host's earlier nodes, a host to the
    # nodes in its ``peers``. (When both sides of a pair connect, Fast DDS 2.14 gets no link.)
    peers = [("127.0.0.1", link.port + other) for other in range(index) if link.port]
    peers += list(link.peers)
    whitelist = "".join(f"<address>{escape(a)}</address>" for a in link.bind)
    builtin = ("<builtin><initialPeersList>" + "".join(_tcp_locator(a, p) for a, p in peers)
               + "</initialPeersList></builtin>") if peers else ""  # Fast DDS refuses it empty
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>juggler_tls</transport_id>
      <type>TCPv4</type>
      {f"<interfaceWhiteList>{whitelist}</interfaceWhiteList>" if whitelist else ""}
      {f"<listening_ports><port>{listen}</port></listening_ports>" if listen else ""}
      <enable_tcp_nodelay>true</enable_tcp_nodelay>
      <sendBufferSize>4194304</sendBufferSize>
      <receiveBufferSize>4194304</receiveBufferSize>
      <tls>
        <private_key_file>{escape(str(files["key"]))}</private_key_file>
        <cert_chain_file>{escape(str(files["cert"]))}</cert_chain_file>
        <verify_file>{escape(str(files["ca"]))}</verify_file>
        <verify_mode>
          <verify>VERIFY_PEER</verify>
          <verify>VERIFY_FAIL_IF_NO_PEER_CERT</verify>
        </verify_mode>
        <options>
          <option>DEFAULT_WORKAROUNDS</option>
          <option>NO_SSLV2</option>
          <option>NO_SSLV3</option>
          <option>NO_TLSV1</option>
          <option>NO_TLSV1_1</option>
        </options>
      </tls>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="juggler_tcp_tls" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>juggler_tls</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      {builtin}
    </rtps>
  </participant>
</profiles>
"""


def write_certificates(folder: str | Path, hosts: Iterable[str], days: int = 365,
                       ca_name: str = "robot juggler CA") -> dict[str, Path]:
    """A CA and one key + certificate per host in ``folder`` (created; keys mode 0600).

    Returns the paths by name (``ca``, and each host). EC P-256 keys, SHA-256 signatures; the
    host certificates carry the host name as common name and DNS SAN, and are usable for both
    TLS client and server authentication (every DDS participant is both).
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.UTC)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=days)

    def save_key(key: ec.EllipticCurvePrivateKey, path: Path) -> None:
        path.write_bytes(key.private_bytes(serialization.Encoding.PEM,
                                           serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))
        path.chmod(0o600)

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, ca_name)])
    ca_cert = (x509.CertificateBuilder().subject_name(ca_subject).issuer_name(ca_subject)
               .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(start).not_valid_after(end)
               .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
               .add_extension(x509.KeyUsage(False, False, False, False, False, True, True,
                                            False, False), critical=True)
               .sign(ca_key, hashes.SHA256()))
    paths = {"ca": folder / "ca.pem"}
    paths["ca"].write_bytes(ca_cert.public_bytes(serialization.Encoding.PEM))
    save_key(ca_key, folder / "ca.key")
    for host in hosts:
        if not host or "/" in host:
            raise ParameterError("host", f"'{host}' is not a host name")
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder()
                .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, host)]))
                .issuer_name(ca_subject).public_key(key.public_key())
                .serial_number(x509.random_serial_number())
                .not_valid_before(start).not_valid_after(end)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.SubjectAlternativeName([x509.DNSName(host)]), critical=False)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                      ExtendedKeyUsageOID.CLIENT_AUTH]),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        paths[host] = folder / f"{host}.pem"
        paths[host].write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        save_key(key, folder / f"{host}.key")
    return paths


def node_environments(transport: str, names: Sequence[str], env: Mapping[str, str],
                      folder: Path) -> dict[str, dict[str, str]]:
    """The extra environment of each node (``names`` in start order) for ``transport``;
    ``tcp-tls`` profiles are written into ``folder``."""
    # With LOCALHOST, rmw_fastrtps (Jazzy) replaces a profile's transports by its own SHM +
    # UDPv4 (measured): the profiles switch multicast off themselves, and list their peers.
    subnet = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    if transport != "tcp-tls":
        path = profile_for(transport)
        return {name: ({PROFILE_ENV: str(path), **subnet} if path else {}) for name in names}
    link = link_from_environment(env, len(names))
    link.files()  # missing certificates: one clear line before any node starts
    folder.mkdir(parents=True, exist_ok=True)
    extra: dict[str, dict[str, str]] = {}
    for index, name in enumerate(names):
        path = folder / f"fastdds_{name}.xml"
        path.write_text(tcp_tls_profile(link, index))
        extra[name] = {PROFILE_ENV: str(path), **subnet}
    return extra
