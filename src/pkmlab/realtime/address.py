"""Addresses, and the virtual target's listening socket, without numpy or numba.

`pkmlab target serve` binds its port and says so with only this imported: building the plant
(importing the scenarios and loading the compiled kernels) takes seconds, and the datagrams that
a controller sends meanwhile wait in the socket's receive buffer until the target serves.
"""

from __future__ import annotations

import ipaddress
import socket

from ..errors import ConfigError

RCVBUF = 1 << 20
"""[bytes] the receive buffer asked for: a controller's HELLOs (one every 50 ms) sent while the
plant is being built fit in it many times over."""


def is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def resolve_address(host: str, port: int, what: str = "--host") -> tuple[str, int]:
    """(IPv4 address, port), or ConfigError naming the bad part."""
    if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
        raise ConfigError(f"--port {port!r}: expected a UDP port number 0-65535")
    try:
        infos = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as e:
        raise ConfigError(f"{what} {host!r}: not an IPv4 address or host name this machine resolves ({e})") from None
    return infos[0][4][0], port


def parse_target(text: str) -> tuple[str, int]:
    """"HOST:PORT" (e.g. "127.0.0.1:5555") -> (host, port); ConfigError otherwise."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) <= 65535:
        raise ConfigError(f"--target {text!r}: expected HOST:PORT, e.g. --target 127.0.0.1:5555")
    return resolve_address(host, int(port), "--target")


def bind_udp(host: str, port: int) -> socket.socket:
    """A non-blocking UDP socket bound to ``host:port`` (port 0: a free one, see getsockname) with
    a receive buffer of RCVBUF bytes; ConfigError naming the address when it cannot be bound."""
    addr = resolve_address(host, port)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
        sock.bind(addr)
    except OSError as e:
        sock.close()
        raise ConfigError(f"cannot listen on udp://{addr[0]}:{addr[1]} ({e.strerror or e}); choose another "
                          f"--port (0 picks a free one)") from None
    sock.setblocking(False)
    return sock
