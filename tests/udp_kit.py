"""UDP helpers for the MAVLink tests."""

import socket


def free_ports(n: int) -> list[int]:
    """``n`` UDP ports on loopback that were free a moment ago."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(('127.0.0.1', 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports
