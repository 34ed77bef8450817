"""A UDP relay that stands for a drone's MAVLink radio link, and can cut it.

With ``--fault cut:uavI@START-END`` the launcher puts one relay between drone I's bridge node
and its PX4-like simulator: both are told the relay's port as their peer, and the relay
forwards each datagram from one to the other (MAVLink endpoints answer whoever spoke last,
so neither notices). While ``cut`` is set every datagram is dropped both ways, as when a
telemetry radio goes out of range; PX4's offboard-loss failsafe and the bridge's link
watchdog then act as they would in the field.
"""

from __future__ import annotations

import collections
import select
import socket
import threading

MAX_DATAGRAM = 65535


class LinkRelay:
    """Forwards datagrams between ``a`` and ``b`` (host, port) on one socket of its own.

    ``port`` is where both ends must send; ``counts`` holds forwarded and dropped datagrams.
    """

    def __init__(self, a: tuple[str, int], b: tuple[str, int], host: str = '127.0.0.1') -> None:
        self.ends = {a: b, b: a}
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, 0))
        self.port = self.sock.getsockname()[1]
        self.cut = False
        self.counts = collections.Counter()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f'link-relay-{self.port}',
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.sock], [], [], 0.05)
            if not ready:
                continue
            try:
                data, sender = self.sock.recvfrom(MAX_DATAGRAM)
            except OSError:
                continue                    # an ICMP for a closed end: not data
            peer = self.ends.get(sender)
            if peer is None:
                self.counts['stranger'] += 1
                continue
            if self.cut:
                self.counts['dropped'] += 1
                continue
            try:
                self.sock.sendto(data, peer)
                self.counts['forwarded'] += 1
            except OSError:
                self.counts['failed'] += 1  # that end is down (a killed node)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.sock.close()
