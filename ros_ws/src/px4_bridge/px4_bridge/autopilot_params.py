"""Autopilot parameters over MAVLink's parameter protocol: the few this stack relies on.

The protocol: PARAM_SET asks for a value; the autopilot answers every set, taken or not,
with a PARAM_VALUE that carries the value it now holds, so a set is confirmed only by an
echo of the value asked for. PARAM_REQUEST_READ asks for one value. Both messages carry the
value in one 4-byte float field; PX4 packs an integer parameter's bytes into it (bytewise
encoding: the INT32 5 travels as the float whose bits are those of 5), and a float as itself.

What the bridge needs of PX4 (SPEC §5): ``COM_OF_LOSS_T`` [s] is how long PX4 keeps flying
the last setpoint after the offboard stream stops, before its failsafe; ``COM_OBL_RC_ACT``
is that failsafe (``OFFBOARD_LOSS_ACTIONS``). A velocity setpoint is flown blind for all of
``COM_OF_LOSS_T``: PX4's default of 1 s at 0.5 m/s is half a metre towards wherever the
drone was going, the fire's edge included. ``COM_LOW_BAT_ACT`` and ``BAT_EMERGEN_THR`` are
the battery failsafe that lands a drone whose energy barrier failed (``LOW_BATTERY_ACTIONS``).
``ParamSync`` sets the first and reads the others at every link-up, and says what it found.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

A = mavlink
OFFBOARD_LOSS_TIMEOUT = 'COM_OF_LOSS_T'
OFFBOARD_LOSS_ACTION = 'COM_OBL_RC_ACT'
# PX4's COM_OBL_RC_ACT values (commander_params.yaml).
OFFBOARD_LOSS_ACTIONS = {0: 'Position mode', 1: 'Altitude mode', 2: 'Manual', 3: 'Return',
                         4: 'Land', 5: 'Hold', 6: 'Terminate', 7: 'Disarm'}
# The battery failsafe: PX4's COM_LOW_BAT_ACT (commander_params.yaml; PX4 ships 0, a warning
# only, with which a drone whose energy barrier failed flies its battery flat) and the
# emergency level BAT_EMERGEN_THR at which 2 and 3 land.
LOW_BATTERY_ACTION = 'COM_LOW_BAT_ACT'
LOW_BATTERY_ACTIONS = {0: 'Warning only', 2: 'Land', 3: 'Return, then land at emergency'}
LOW_BATTERY_LANDS = (2, 3)        # the values that land the drone at BAT_EMERGEN_THR
EMERGENCY_BATTERY = 'BAT_EMERGEN_THR'
# A request not answered is sent again after this long [s]; a set answered with another
# value, at once; at most this many times.
RETRY_S = 0.5
MAX_TRIES = 6


def encode(value: float, param_type: int) -> float:
    """The float field that carries ``value``: an INT32's bytes (PX4's bytewise encoding;
    PX4's parameters are INT32 or REAL32), any other type as the float itself."""
    if param_type == A.MAV_PARAM_TYPE_INT32:
        return struct.unpack('<f', struct.pack('<i', int(value)))[0]
    return float(value)


def decode(field: float, param_type: int) -> float:
    """The value a PARAM_VALUE's float field carries (``encode``'s inverse)."""
    if param_type == A.MAV_PARAM_TYPE_INT32:
        return float(struct.unpack('<i', struct.pack('<f', field))[0])
    return float(field)


def param_id(name: str) -> bytes:
    return name.encode()[:16]


def read_id(field) -> str:
    """A PARAM_* message's param_id as text (pymavlink gives str or bytes, NUL-padded)."""
    text = field.decode(errors='replace') if isinstance(field, bytes) else str(field)
    return text.split('\x00', 1)[0]


@dataclasses.dataclass
class Entry:
    """One parameter the bridge sets (``wanted`` not None) or only reads."""

    name: str
    param_type: int
    wanted: float | None = None
    tolerance: float = 1e-3
    value: float | None = None        # what the autopilot last said
    tries: int = 0
    sent_s: float = -math.inf
    done: bool = False                # confirmed, or given up

    @property
    def confirmed(self) -> bool:
        return self.value is not None and (self.wanted is None
                                           or abs(self.value - self.wanted) <= self.tolerance)


class ParamSync:
    """Set some autopilot parameters and read others, retried until the autopilot answers.

    ``restart()`` at every link-up (the autopilot may have rebooted); ``tick(now, send)``
    sends what is due; ``take(message)`` reads a PARAM_VALUE. ``settled`` once each entry
    is confirmed or has had ``MAX_TRIES`` requests; ``reports`` says what happened.
    """

    def __init__(self, entries: list[Entry], target_system: int,
                 target_component: int = 1) -> None:
        self.entries = {e.name: e for e in entries}
        self.target = (target_system, target_component)
        self.reports: list[str] = []

    def restart(self) -> None:
        for e in self.entries.values():
            e.value, e.tries, e.sent_s, e.done = None, 0, -math.inf, False

    @property
    def settled(self) -> bool:
        return all(e.done for e in self.entries.values())

    def value(self, name: str) -> float | None:
        """What the autopilot last said it holds (None: it has not said)."""
        e = self.entries.get(name)
        return None if e is None else e.value

    def tick(self, now: float, send: Callable[[object], bool]) -> None:
        for e in self.entries.values():
            if e.done or now - e.sent_s < RETRY_S:
                continue
            if e.tries >= MAX_TRIES:
                e.done = True
                self.reports.append(self._gave_up(e))
                continue
            if e.wanted is None:
                message = A.MAVLink_param_request_read_message(*self.target,
                                                               param_id(e.name), -1)
            else:
                message = A.MAVLink_param_set_message(*self.target, param_id(e.name),
                                                      encode(e.wanted, e.param_type),
                                                      e.param_type)
            send(message)
            e.tries += 1
            e.sent_s = now

    def take(self, m) -> None:
        """A PARAM_VALUE from the autopilot."""
        e = self.entries.get(read_id(m.param_id))
        if e is None or e.done:
            return
        value = decode(m.param_value, m.param_type)
        if not math.isfinite(value):
            return
        e.value = value
        if e.confirmed:
            e.done = True
            self.reports.append(self._found(e))
        else:
            # Not taken, or an answer to someone else's read sent before our set arrived:
            # ask again at once; MAX_TRIES such answers and it stays as the autopilot has it.
            e.sent_s = -math.inf

    @staticmethod
    def _found(e: Entry) -> str:
        shown = f'{e.value:g}'
        if e.name == OFFBOARD_LOSS_ACTION:
            shown += f' ({OFFBOARD_LOSS_ACTIONS.get(int(e.value), "unknown")})'
        if e.name == LOW_BATTERY_ACTION:
            shown += f' ({LOW_BATTERY_ACTIONS.get(int(e.value), "unknown")})'
            if int(e.value) not in LOW_BATTERY_LANDS:
                shown += ('; warning: no battery failsafe landing, a drone that cannot get home '
                          'flies until its battery is empty (set it to 2 or 3)')
        return f'{e.name} = {shown}' + (' (set)' if e.wanted is not None else '')

    @staticmethod
    def _gave_up(e: Entry) -> str:
        if e.wanted is not None and e.value is not None:
            return (f'{e.name}: the autopilot keeps {e.value:g}, not {e.wanted:g} '
                    f'({MAX_TRIES} tries)')
        return f'{e.name}: no answer from the autopilot ({MAX_TRIES} tries)'
