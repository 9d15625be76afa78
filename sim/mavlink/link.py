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
from typing import Protocol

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
        """True only for sockets on 127.0.0.0/8, ::1 or ``localhost`` (serial reaches real hardware)."""
        if self.kind == "serial":
            return False
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return False  # other host names are not resolved: they may point anywhere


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
    """Parse ``udpout:H:P`` (send to H:P), ``udpin:H:P`` / ``udp:H:P`` (listen on H:P, reply to the sender),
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
    """Refuse endpoints that can reach another machine or real hardware unless ``allow_remote``."""
    if ep.is_loopback or allow_remote:
        return
    what = (
        f"serial port {ep.device} reaches real hardware"
        if ep.kind == "serial"
        else (
            f"host {ep.host} is not loopback"
            + (" (0.0.0.0 listens on every interface)" if ep.host == "0.0.0.0" else "")
        )
    )
    raise LinkError(
        f"endpoint '{ep.text}' refused: {what}; pass --allow-remote to stream to other machines or "
        "real vehicles"
    )


class Link(Protocol):
    """Moves bytes to and from one endpoint."""

    endpoint: Endpoint
    dropped: int
    #: True when each read chunk is one datagram (parse it on its own: a bad datagram cannot eat the next one)
    datagram: bool

    def write(self, packets: list[bytes]) -> None:
        """Send packets (one datagram each on UDP); raises LinkError when the link has failed."""
        ...

    def read(self) -> list[bytes]:
        """Whatever has arrived (possibly nothing), as chunks; never blocks."""
        ...

    def close(self) -> None:
        """Release the socket or device."""
        ...


def _resolve(ep: Endpoint, kind: int) -> tuple[int, tuple[object, ...]]:
    try:
        infos = socket.getaddrinfo(ep.host, ep.port, type=kind)
    except socket.gaierror as exc:
        raise LinkError(
            f"endpoint '{ep.text}': cannot resolve host '{ep.host}' ({exc.strerror}); "
            "check the name or use an IP address"
        ) from None
    fam, _, _, _, addr = infos[0]
    return fam, addr


class UdpOutLink:
    """Sends datagrams to HOST:PORT from an ephemeral local port; replies to that port are read."""

    datagram = True

    def __init__(self, ep: Endpoint) -> None:
        self.endpoint = ep
        self.dropped = 0
        fam, self.addr = _resolve(ep, socket.SOCK_DGRAM)
        self.sock = socket.socket(fam, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        # on loopback, bind to loopback too: the reply port is then unreachable from the network
        if ep.is_loopback:
            self.sock.bind((str(self.addr[0]), 0))

    def write(self, packets: list[bytes]) -> None:
        for buf in packets:
            try:
                self.sock.sendto(buf, self.addr)
            except BlockingIOError:
                self.dropped += 1
            except ConnectionRefusedError:
                self.dropped += (
                    1  # ICMP port unreachable from an earlier datagram: the receiver may start later
                )
            except OSError as exc:
                raise LinkError(
                    f"endpoint '{self.endpoint.text}': send failed ({exc.strerror}); "
                    "is the network/host reachable?"
                ) from None

    def read(self) -> list[bytes]:
        chunks = []
        for _ in range(64):
            try:
                data, _addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break  # ICMP errors surface here on some systems; nothing to read
            chunks.append(data)
        return chunks

    def close(self) -> None:
        self.sock.close()


class UdpInLink:
    """Listens on HOST:PORT; sends to whoever sent the last datagram (as MAVProxy's udpin master does)."""

    datagram = True

    def __init__(self, ep: Endpoint) -> None:
        self.endpoint = ep
        self.dropped = 0
        fam, addr = _resolve(ep, socket.SOCK_DGRAM)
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
        self.peer: tuple[object, ...] | None = None

    def write(self, packets: list[bytes]) -> None:
        if self.peer is None:
            self.dropped += len(packets)  # nobody has spoken yet: no address to answer
            return
        for buf in packets:
            try:
                self.sock.sendto(buf, self.peer)
            except (BlockingIOError, ConnectionRefusedError):
                self.dropped += 1
            except OSError as exc:
                raise LinkError(
                    f"endpoint '{self.endpoint.text}': send to {self.peer} failed ({exc.strerror})"
                ) from None

    def read(self) -> list[bytes]:
        chunks = []
        for _ in range(64):
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            self.peer = addr
            chunks.append(data)
        return chunks

    def close(self) -> None:
        self.sock.close()


class TcpLink:
    """TCP client (e.g. ArduPilot SITL's tcp:5760)."""

    datagram = False

    def __init__(self, ep: Endpoint, timeout_s: float = 5.0) -> None:
        self.endpoint = ep
        self.dropped = 0
        try:
            self.sock = socket.create_connection((ep.host, ep.port), timeout=timeout_s)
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

    def write(self, packets: list[bytes]) -> None:
        try:
            self.sock.sendall(b"".join(packets))
        except OSError as exc:
            raise LinkError(
                f"endpoint '{self.endpoint.text}': connection lost ({exc.strerror or exc})"
            ) from None

    def read(self) -> list[bytes]:
        chunks = []
        self.sock.setblocking(False)
        try:
            for _ in range(64):
                try:
                    data = self.sock.recv(65536)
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
        return [b"".join(chunks)] if chunks else []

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

    def write(self, packets: list[bytes]) -> None:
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

    def read(self) -> list[bytes]:
        try:
            data = os.read(self.fd, 65536)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError as exc:
            raise LinkError(f"endpoint '{self.endpoint.text}': read failed ({exc.strerror})") from None
        return [data] if data else []

    def close(self) -> None:
        try:
            os.close(self.fd)
        except OSError:
            pass


def open_link(ep: Endpoint, *, allow_remote: bool = False, timeout_s: float = 5.0) -> Link:
    """Open an endpoint after the loopback check; raises :class:`LinkError` with a one-line reason."""
    check_allowed(ep, allow_remote)
    if ep.kind == "udpout":
        return UdpOutLink(ep)
    if ep.kind == "udpin":
        return UdpInLink(ep)
    if ep.kind == "tcp":
        return TcpLink(ep, timeout_s)
    return SerialLink(ep)
