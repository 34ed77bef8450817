"""One MAVLink 2 endpoint over UDP: pymavlink's codec on a plain non-blocking socket.

Both ends of the bridge use it: the bridge (bound to the offboard API port, 14540 + i, as
MAVSDK and MAVROS are) and the PX4-like simulator (bound to 14580 + i, sending to 14540 + i,
as PX4 SITL does). The peer is the configured address until a datagram arrives; from then on
it is whoever sent the last one, so a link finds an autopilot that speaks first (PX4 SITL) and
one that waits to be spoken to (VOXL 2's mavlink-server) alike.
"""

from __future__ import annotations

import errno
import socket
import struct
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

# A datagram larger than any MAVLink 2 frame (280 bytes) is not ours.
MAX_DATAGRAM = 2048
# MAVLink 2 signing timestamps count 10 µs since 2015-01-01 (the MAVLink signing spec).
SIGNING_EPOCH_S = 1420070400
# Linux's socket option (and control message) for nanosecond receive stamps; a timespec.
SO_TIMESTAMPNS = getattr(socket, 'SO_TIMESTAMPNS', 35)
_TIMESPEC = struct.Struct('@qq')


def load_signing_key(path: str | Path) -> bytes:
    """A MAVLink 2 signing key from a file: 32 raw bytes, or 64 hex digits (one line)."""
    data = Path(path).read_bytes()
    if len(data) == 32:
        return data
    text = data.decode('ascii', errors='replace').strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b''
    if len(key) != 32:
        raise ValueError(f'signing key file {str(path)!r} must hold 32 bytes or 64 hex digits')
    return key


def free_udp_ports(n: int, host: str = '127.0.0.1') -> list[int]:
    """``n`` UDP ports on ``host`` that were free a moment ago (for tests and benchmarks)."""
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    try:
        for s in socks:
            s.bind((host, 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


class UdpLink:
    """A MAVLink endpoint on ``bind`` (host, port), talking to ``peer`` (host, port) or to the
    last sender.

    Parameters
    ----------
    bind : (host, port)
        Where to listen; port 0 picks a free one (``port`` tells which).
    peer : (host, port), optional
        Where to send before anything was heard.
    system_id, component_id : int
        This end's MAVLink ids.
    """

    def __init__(self, bind: tuple[str, int], peer: tuple[str, int] | None = None,
                 system_id: int = 255, component_id: int = 190) -> None:
        if not (1 <= system_id <= 255 and 0 <= component_id <= 255):
            raise ValueError(f'MAVLink ids must be system 1..255, component 0..255, got '
                             f'{system_id}, {component_id}')
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.peer = peer
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True        # garbage is skipped, not raised
        self.last_heard_s: float | None = None
        self.sent = 0
        # Datagrams or frames that did not decode, or (with signing) were unsigned or signed
        # with another key.
        self.bad = 0

    def enable_signing(self, key: bytes, link_id: int = 0) -> None:
        """Sign every message sent and accept only messages signed with ``key``."""
        if len(key) != 32:
            raise ValueError('a MAVLink 2 signing key is 32 bytes')
        signing = self.mav.signing
        signing.secret_key = key
        signing.sign_outgoing = True
        signing.allow_unsigned_callback = None          # unsigned or badly signed: dropped
        signing.link_id = link_id
        signing.timestamp = int(max(time.time() - SIGNING_EPOCH_S, 0) * 1e5)

    def send(self, message) -> bool:
        """Send one message to the peer; False when there is no peer yet or the send failed."""
        if self.peer is None:
            return False
        try:
            self.sock.sendto(message.pack(self.mav), self.peer)
        except OSError:
            return False                      # a dropped link: the caller's watchdog says so
        self.sent += 1
        return True

    def receive(self) -> list:
        """Every message that arrived since the last call (bad frames counted, dropped)."""
        return [m for m, _ in self.receive_stamped()]

    def stamp_arrivals(self) -> None:
        """Have the kernel stamp each datagram's arrival (Linux SO_TIMESTAMPNS), for
        ``receive_stamped``."""
        self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)

    def receive_stamped(self) -> list[tuple[object, float]]:
        """``receive``, with each message's arrival time [s, wall clock]: the kernel's stamp
        after ``stamp_arrivals``, else the time it was read."""
        out = []
        while True:
            try:
                data, ancillary, _, sender = self.sock.recvmsg(
                    MAX_DATAGRAM, socket.CMSG_SPACE(_TIMESPEC.size))
            except BlockingIOError:
                return out
            except OSError as exc:
                if exc.errno in (errno.ECONNREFUSED, errno.EAGAIN):
                    continue                  # the peer's port was closed: an ICMP, not data
                return out
            stamp = time.time()
            for level, kind, value in ancillary:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                    sec, nsec = _TIMESPEC.unpack(value[:_TIMESPEC.size])
                    stamp = sec + nsec * 1e-9
            out.extend((m, stamp) for m in self._decode(data, sender))

    def _decode(self, data: bytes, sender) -> list:
        """The good messages of one datagram; bad frames counted; a sender heard from
        becomes the peer."""
        try:
            messages = self.mav.parse_buffer(data) or []
        except mavlink.MAVError:
            self.bad += 1
            return []
        good = [m for m in messages if m.get_type() != 'BAD_DATA']
        self.bad += len(messages) - len(good)
        if good:
            self.peer = sender
            self.last_heard_s = time.monotonic()
        return good

    def close(self) -> None:
        self.sock.close()
