"""Endpoints: parse ``udpout:/udpin:/tcp:/serial`` strings, refuse non-loopback ones by default, move bytes.

Plain sockets and termios (no pyserial needed), non-blocking reads, so a stream never waits on a peer and any
bytes arriving (including garbage) are only parsed, never trusted.
"""

from __future__ import annotations

import errno
import ipaddress
import os
import socket
from dataclasses import dataclass
from typing import Any, Protocol

SERIAL_BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600, 1000000, 1500000)


class LinkError(RuntimeError):
    """An endpoint cannot be opened or has failed; one line naming the endpoint and the fix."""


@dataclass(frozen=True, slots=True)
class Endpoint:
    """A parsed endpoint. kind: udpout | udpin | tcp | serial; host/port for sockets, device/baud else."""

    text: str
    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 57600

    @property
    def is_loopback(self) -> bool:
        """True when the host resolves only to loopback addresses (serial always reaches real hardware).

        Classified by address, not by spelling: ``localhost``, ``LOCALHOST``, ``127.1``, ``0x7f000001`` and
        ``[::ffff:127.0.0.1]`` are loopback because getaddrinfo resolves them to 127.0.0.0/8, ::1 or an
        IPv4-mapped 127.x address; a name that does not resolve is not known to be loopback.
        """
        if self.kind == "serial":
            return False
        try:
            return all(is_loopback_address(a) for a in resolve_addresses(self.host, self.port))
        except OSError:
            return False


def is_loopback_address(address: str) -> bool:
    """Whether a numeric IP address (as getaddrinfo returns it) is loopback, IPv4-mapped IPv6 included."""
    ip = ipaddress.ip_address(address.split("%", 1)[0])
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback


def resolve_addresses(host: str, port: int) -> list[str]:
    """Every numeric address ``host`` resolves to (raises OSError / socket.gaierror when it does not)."""
    if not host:
        raise socket.gaierror(socket.EAI_NONAME, "empty host")
    return [str(info[4][0]) for info in socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)]


def _host_port(text: str, rest: str) -> tuple[str, int]:
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        raise LinkError(
            f"endpoint '{text}': expected HOST:PORT after the prefix, e.g. udpout:127.0.0.1:14550"
        )
    host = host.strip("[]")
    try:
        p = int(port)
    except ValueError:
        raise LinkError(
            f"endpoint '{text}': port '{port}' is not a number; e.g. udpout:127.0.0.1:14550"
        ) from None
    if not 0 < p < 65536:
        raise LinkError(f"endpoint '{text}': port {p} is outside 1..65535")
    return host, p


def parse_endpoint(text: str) -> Endpoint:
    """Parse ``udpout:H:P`` (send to H:P), ``udpin:H:P`` / ``udp:H:P`` (listen on H:P, reply to the proven vehicle),
    ``tcp:H:P`` (connect), or a serial device ``/dev/ttyUSB0[:BAUD|,BAUD]`` / ``serial:/dev/ttyACM0:57600``.
    """
    t = text.strip()
    low = t.lower()
    for prefix, kind in (("udpout:", "udpout"), ("udpin:", "udpin"), ("udp:", "udpin"), ("tcp:", "tcp")):
        if low.startswith(prefix):
            host, port = _host_port(t, t[len(prefix) :])
            return Endpoint(t, kind, host=host, port=port)
    dev = t[len("serial:") :] if low.startswith("serial:") else t
    if dev.startswith("/dev/") or low.startswith("serial:") or low.startswith("com"):
        baud = 57600
        for sep in (",", ":"):
            head, s, tail = dev.rpartition(sep)
            if s and tail.isdigit():
                dev, baud = head, int(tail)
                break
        if baud not in SERIAL_BAUDS:
            raise LinkError(f"endpoint '{t}': baud {baud} is not one of {SERIAL_BAUDS}")
        return Endpoint(t, "serial", device=dev, baud=baud)
    raise LinkError(
        f"endpoint '{t}' not understood: use udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT "
        "or /dev/ttyX[,BAUD]"
    )


def check_allowed(ep: Endpoint, allow_remote: bool) -> None:
    """Refuse endpoints that can reach another machine or real hardware unless ``allow_remote``.

    A socket host is allowed when every address it resolves to is loopback (:attr:`Endpoint.is_loopback`).
    """
    if allow_remote or ep.is_loopback:
        return
    if ep.kind == "serial":
        what = f"serial port {ep.device} reaches real hardware"
    else:
        try:
            addrs = sorted(set(resolve_addresses(ep.host, ep.port)))
        except OSError:
            addrs = []
        if not addrs:
            what = f"host '{ep.host}' does not resolve here, so it is not known to be loopback"
        else:
            shown = "" if addrs == [ep.host] else f" (it resolves to {', '.join(addrs)})"
            what = f"host '{ep.host}'{shown} is not loopback" + (
                " (0.0.0.0 listens on every interface)" if "0.0.0.0" in addrs or "::" in addrs else ""
            )
    raise LinkError(
        f"endpoint '{ep.text}' refused: {what}; pass --allow-remote to stream to other machines or "
        "real vehicles"
    )


#: A socket address as the socket module gives it: (host, port) or (host, port, flowinfo, scope_id).
SockAddr = tuple[Any, ...]


class Link(Protocol):
    """Moves bytes to and from one endpoint."""

    endpoint: Endpoint
    dropped: int
    #: True when each read chunk is one datagram (parse it on its own: a bad datagram cannot eat the next one)
    datagram: bool

    def write(self, packets: list[bytes], dest: SockAddr | None = None) -> None:
        """Send packets (one datagram each on UDP); raises LinkError when the link has failed.

        ``dest`` is the proven vehicle address for a ``udpin`` link (ignored by the others).
        """
        ...

    def read(self, max_chunks: int) -> list[tuple[bytes, SockAddr | None]]:
        """At most ``max_chunks`` of whatever has arrived, with the sender's address (None on TCP/serial)."""
        ...

    def close(self) -> None:
        """Release the socket or device."""
        ...


def _resolve(ep: Endpoint, kind: int, allow_remote: bool) -> tuple[int, SockAddr]:
    """Resolve once and check that very address (no second lookup between check and use)."""
    try:
        infos = socket.getaddrinfo(ep.host, ep.port, type=kind)
    except socket.gaierror as exc:
        raise LinkError(
            f"endpoint '{ep.text}': cannot resolve host '{ep.host}' ({exc.strerror}); "
            "check the name or use an IP address"
        ) from None
    fam, _, _, _, addr = infos[0]
    if not allow_remote and not is_loopback_address(str(addr[0])):
        raise LinkError(
            f"endpoint '{ep.text}' refused: host '{ep.host}' resolves to {addr[0]}, which is not loopback; "
            "pass --allow-remote to stream to other machines or real vehicles"
        )
    return fam, tuple(addr)


def same_address(a: SockAddr | None, b: SockAddr | None) -> bool:
    """Whether two socket addresses name the same host and port (flowinfo and scope ignored)."""
    return a is not None and b is not None and tuple(a[:2]) == tuple(b[:2])


def _recv_datagrams(sock: socket.socket, max_chunks: int) -> list[tuple[bytes, SockAddr | None]]:
    chunks: list[tuple[bytes, SockAddr | None]] = []
    for _ in range(max_chunks):
        try:
            data, addr = sock.recvfrom(65536)  # the whole datagram, so an oversized one is consumed too
        except (BlockingIOError, InterruptedError):
            break
        except OSError:
            break  # ICMP errors surface here on some systems; nothing to read
        chunks.append((data, tuple(addr)))
    return chunks


class UdpOutLink:
    """Sends datagrams to HOST:PORT from an ephemeral local port; replies to that port are read."""

    datagram = True

    def __init__(self, ep: Endpoint, allow_remote: bool = False) -> None:
        self.endpoint = ep
        self.dropped = 0
        fam, self.addr = _resolve(ep, socket.SOCK_DGRAM, allow_remote)
        self.sock = socket.socket(fam, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        # on loopback, bind to loopback too: the reply port is then unreachable from the network
        if is_loopback_address(str(self.addr[0])):
            self.sock.bind((str(self.addr[0]), 0))

    def write(self, packets: list[bytes], dest: SockAddr | None = None) -> None:
        for buf in packets:
            try:
                self.sock.sendto(buf, self.addr)
            except BlockingIOError:
                self.dropped += 1
            except ConnectionRefusedError:
                self.dropped += 1  # ICMP port unreachable from an earlier datagram: the receiver may start later
            except OSError as exc:
                raise LinkError(
                    f"endpoint '{self.endpoint.text}': send failed ({exc.strerror}); "
                    "is the network/host reachable?"
                ) from None

    def read(self, max_chunks: int) -> list[tuple[bytes, SockAddr | None]]:
        return _recv_datagrams(self.sock, max_chunks)

    def close(self) -> None:
        self.sock.close()


class UdpInLink:
    """Listens on HOST:PORT; sends only to the addresses of vehicles that proved themselves.

    Unlike MAVProxy's ``udpin`` master (which answers whoever spoke last), the streamer calls
    :meth:`accept_peer` once a vehicle's valid HEARTBEAT arrived from an address; :meth:`write` sends nowhere
    else, so a stray datagram cannot redirect the stream.
    """

    datagram = True

    def __init__(self, ep: Endpoint, allow_remote: bool = False) -> None:
        self.endpoint = ep
        self.dropped = 0
        fam, addr = _resolve(ep, socket.SOCK_DGRAM, allow_remote)
        self.sock = socket.socket(fam, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind(addr)
        except OSError as exc:
            self.sock.close()
            raise LinkError(
                f"endpoint '{ep.text}': cannot listen ({exc.strerror}); is the port in use?"
            ) from None
        self.sock.setblocking(False)
        self.peers: list[SockAddr] = []

    def accept_peer(self, addr: SockAddr) -> None:
        """Allow sending to ``addr`` (a vehicle that proved itself there)."""
        if not any(same_address(addr, p) for p in self.peers):
            self.peers.append(tuple(addr))

    def write(self, packets: list[bytes], dest: SockAddr | None = None) -> None:
        if dest is None or not any(same_address(dest, p) for p in self.peers):
            self.dropped += len(packets)  # no proven vehicle at that address: send nothing
            return
        for buf in packets:
            try:
                self.sock.sendto(buf, dest)
            except (BlockingIOError, ConnectionRefusedError):
                self.dropped += 1
            except OSError as exc:
                raise LinkError(
                    f"endpoint '{self.endpoint.text}': send to {dest} failed ({exc.strerror})"
                ) from None

    def read(self, max_chunks: int) -> list[tuple[bytes, SockAddr | None]]:
        return _recv_datagrams(self.sock, max_chunks)

    def close(self) -> None:
        self.sock.close()


class TcpLink:
    """TCP client (e.g. ArduPilot SITL's tcp:5760)."""

    datagram = False

    def __init__(self, ep: Endpoint, timeout_s: float = 5.0, allow_remote: bool = False) -> None:
        self.endpoint = ep
        self.dropped = 0
        _, addr = _resolve(ep, socket.SOCK_STREAM, allow_remote)
        try:
            self.sock = socket.create_connection((str(addr[0]), int(addr[1])), timeout=timeout_s)
        except (ConnectionRefusedError, TimeoutError) as exc:
            raise LinkError(
                f"endpoint '{ep.text}': cannot connect ({exc.__class__.__name__}); is the vehicle or "
                "SITL listening on that port?"
            ) from None
        except OSError as exc:
            raise LinkError(
                f"endpoint '{ep.text}': cannot connect ({exc.strerror}); check host and port"
            ) from None
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.settimeout(timeout_s)

    def write(self, packets: list[bytes], dest: SockAddr | None = None) -> None:
        try:
            self.sock.sendall(b"".join(packets))
        except OSError as exc:
            raise LinkError(
                f"endpoint '{self.endpoint.text}': connection lost ({exc.strerror or exc})"
            ) from None

    def read(self, max_chunks: int) -> list[tuple[bytes, SockAddr | None]]:
        chunks = []
        self.sock.setblocking(False)
        try:
            for _ in range(max_chunks):
                try:
                    data = self.sock.recv(4096)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError as exc:
                    raise LinkError(
                        f"endpoint '{self.endpoint.text}': connection lost ({exc.strerror})"
                    ) from None
                if not data:
                    raise LinkError(f"endpoint '{self.endpoint.text}': connection closed by the peer")
                chunks.append(data)
        finally:
            self.sock.settimeout(5.0)
        return [(c, None) for c in chunks]

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


class SerialLink:
    """A serial device in raw mode at the endpoint's baud (termios; Linux/macOS)."""

    datagram = False

    def __init__(self, ep: Endpoint) -> None:
        import termios
        import tty

        self.endpoint = ep
        self.dropped = 0
        try:
            self.fd = os.open(ep.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            hint = (
                "is the radio/autopilot plugged in?"
                if exc.errno == errno.ENOENT
                else "check permissions (dialout)"
            )
            raise LinkError(
                f"endpoint '{ep.text}': cannot open {ep.device} ({exc.strerror}); {hint}"
            ) from None
        try:
            tty.setraw(self.fd)
            attrs = termios.tcgetattr(self.fd)
            speed = getattr(termios, f"B{ep.baud}")
            attrs[4] = attrs[5] = speed
            termios.tcsetattr(self.fd, termios.TCSANOW, attrs)
        except (termios.error, AttributeError, OSError) as exc:
            os.close(self.fd)
            raise LinkError(
                f"endpoint '{ep.text}': {ep.device} is not a usable serial port ({exc})"
            ) from None

    def write(self, packets: list[bytes], dest: SockAddr | None = None) -> None:
        data = b"".join(packets)
        try:
            n = os.write(self.fd, data)
        except BlockingIOError:
            self.dropped += len(packets)
            return
        except OSError as exc:
            raise LinkError(f"endpoint '{self.endpoint.text}': write failed ({exc.strerror})") from None
        if n < len(data):
            self.dropped += 1  # the radio is saturated: the rest is lost, as on a real link

    def read(self, max_chunks: int) -> list[tuple[bytes, SockAddr | None]]:
        chunks: list[tuple[bytes, SockAddr | None]] = []
        for _ in range(max_chunks):
            try:
                data = os.read(self.fd, 4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                raise LinkError(f"endpoint '{self.endpoint.text}': read failed ({exc.strerror})") from None
            if not data:
                break
            chunks.append((data, None))
        return chunks

    def close(self) -> None:
        try:
            os.close(self.fd)
        except OSError:
            pass


def open_link(ep: Endpoint, *, allow_remote: bool = False, timeout_s: float = 5.0) -> Link:
    """Open an endpoint after the loopback check; raises :class:`LinkError` with a one-line reason."""
    check_allowed(ep, allow_remote)
    if ep.kind == "udpout":
        return UdpOutLink(ep, allow_remote)
    if ep.kind == "udpin":
        return UdpInLink(ep, allow_remote)
    if ep.kind == "tcp":
        return TcpLink(ep, timeout_s, allow_remote)
    return SerialLink(ep)
