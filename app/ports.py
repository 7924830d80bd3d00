"""Ports: bind them ourselves, so a port in use is a clear error and never a silent move."""
from __future__ import annotations

import ipaddress
import socket


class PortInUse(OSError):
    pass


def is_loopback(host: str) -> bool:
    """True for addresses only this machine can reach (127.0.0.0/8, ::1, localhost)."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to anything


def _family(host: str) -> int:
    return socket.AF_INET6 if ":" in host else socket.AF_INET


def bind_socket(host: str, port: int, what: str = "port") -> socket.socket:
    """A listening TCP socket on host:port (port 0: a free one), or PortInUse."""
    # proto IPPROTO_TCP, not 0: asyncio sets TCP_NODELAY only on sockets that say they are
    # TCP, and without it a response's header and body segments wait for a delayed ACK (40 ms)
    sock = socket.socket(_family(host), socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise PortInUse(f"{what} {host}:{port} is not available ({exc.strerror or exc}); "
                        f"choose another with --{what.replace(' ', '-')}") from None
    sock.listen(1024)  # a room of pages connecting at once: a full backlog drops SYNs (retried after 1 s)
    sock.set_inheritable(True)
    return sock


def ensure_free(host: str, port: int, what: str = "port") -> None:
    """Raise PortInUse unless host:port can be bound now (port 0 always can)."""
    if port == 0:
        return
    bind_socket(host, port, what).close()


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket(_family(host), socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]
