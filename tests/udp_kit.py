"""UDP helpers for the MAVLink tests."""

from px4_bridge.mavlink_link import free_udp_ports as free_ports  # noqa: F401


def free_udp_block(n: int, host: str = '127.0.0.1') -> int:
    """The first of ``n`` consecutive UDP ports on ``host`` that were all free a moment ago
    (``--backend px4`` puts drone i on base + i − 1)."""
    import random
    import socket
    for _ in range(200):
        base = random.randrange(30000, 60000 - n)
        socks = []
        try:
            for port in range(base, base + n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((host, port))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError(f'no {n} consecutive free UDP ports on {host}')
