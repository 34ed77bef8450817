"""Scenario section ``px4``: where each drone's autopilot is, for ``--backend px4``.

PX4 SITL multi-vehicle (``Tools/simulation/sitl_multiple_run.sh``, or ``make px4_sitl`` with
``-i N``): instance k (0-based) sends its offboard MAVLink link to UDP ``14540 + k`` on
localhost, has system id ``k + 1``, and its local NED frame begins where it was spawned.
A fleet of real drones (ModalAI Seeker / VOXL 2) is reached the same way through each
companion computer's MAVLink router, usually with one EKF origin for all. Drone i of the
mission (1-based) is autopilot ``i − 1`` of this numbering.
"""

from __future__ import annotations

import dataclasses
import ipaddress

from fire_env.params import ParameterError, param, require_length

LOCAL_ORIGINS = ('spawn', 'shared')
TANKS = ('telemetry', 'model')
# COM_OF_LOSS_T each bridge sets [s]: half PX4's default, ten setpoint periods at 20 Hz.
OFFBOARD_LOSS_TIMEOUT_S = 0.5
# The largest COM_OF_LOSS_T PX4 takes [s] (commander_params.yaml).
OFFBOARD_LOSS_TIMEOUT_MAX_S = 60.0


def require_offboard_loss_timeout(name: str, value: float, setpoint_rate_hz: float) -> None:
    """0 (leave the autopilot's), or from two setpoint periods (shorter, one late datagram
    would set PX4's failsafe off) to PX4's largest."""
    low, high = 2.0 / setpoint_rate_hz, OFFBOARD_LOSS_TIMEOUT_MAX_S
    if not (isinstance(value, (int, float)) and (value == 0.0 or low <= value <= high)):
        raise ParameterError(f'{name} must be 0 (leave the autopilot\'s) or in '
                             f'[{low:g}, {high:g}] s, got {value!r}')


@dataclasses.dataclass(frozen=True)
class Px4Params:
    """Scenario section ``px4``."""

    bind_host: str = param('127.0.0.1', '', 'address the bridges listen on for their '
                           'autopilots (0.0.0.0: every interface, for real drones)')
    base_port: int = param(14540, '', 'drone i\'s bridge listens on base_port + i − 1 (PX4 '
                           'SITL instance i − 1 sends its offboard link there)')
    system_id_base: int = param(1, '', 'drone i\'s autopilot has system id '
                                'system_id_base + i − 1 (PX4 SITL: instance + 1)')
    local_origin: str = param('spawn', '', 'where each autopilot\'s local frame begins in the '
                              'map: spawn (at the drone\'s start position, as in PX4 SITL '
                              'multi-vehicle) or shared (at origin_m, one EKF origin for '
                              'the fleet)')
    origin_m: tuple[float, ...] = param((0.0, 0.0), 'm', 'the shared local origin in the '
                                        'map frame (local_origin: shared)')
    offboard_loss_timeout_s: float = param(
        OFFBOARD_LOSS_TIMEOUT_S, 's', 'COM_OF_LOSS_T each bridge sets on its autopilot at '
        'every link-up: how long it flies its last setpoint once the stream stops, before '
        "its failsafe (PX4's default: 1 s; 0: leave the autopilot's); backends px4, mavlink")
    tank: str = param('model', '', 'the tank level: model (the bridge integrates the pump '
                      'flow and refills on the pad; PX4 reports no tank) or telemetry (a '
                      'NAMED_VALUE_FLOAT "water" from the vehicle)')

    def __post_init__(self) -> None:
        s = 'px4.'
        try:
            ipaddress.ip_address(self.bind_host)
        except ValueError:
            raise ParameterError(f'{s}bind_host must be an IP address, got '
                                 f'{self.bind_host!r}') from None
        if not 1024 <= self.base_port <= 65000:
            raise ParameterError(f'{s}base_port must be in 1024..65000, got {self.base_port}')
        if not 1 <= self.system_id_base <= 250:
            raise ParameterError(f'{s}system_id_base must be in 1..250, got '
                                 f'{self.system_id_base}')
        if self.local_origin not in LOCAL_ORIGINS:
            raise ParameterError(f'{s}local_origin must be one of {", ".join(LOCAL_ORIGINS)}, '
                                 f'got {self.local_origin!r}')
        require_length(s + 'origin_m', self.origin_m, 2)
        require_offboard_loss_timeout(s + 'offboard_loss_timeout_s',
                                      self.offboard_loss_timeout_s, 20.0)
        if self.tank not in TANKS:
            raise ParameterError(f'{s}tank must be one of {", ".join(TANKS)}, got '
                                 f'{self.tank!r}')

    def origin_of(self, start_m: tuple[float, float]) -> tuple[float, float]:
        """Where the local frame of the drone starting at ``start_m`` begins in the map."""
        if self.local_origin == 'spawn':
            return float(start_m[0]), float(start_m[1])
        return float(self.origin_m[0]), float(self.origin_m[1])
