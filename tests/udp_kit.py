"""UDP helpers for the MAVLink tests."""

from px4_bridge.mavlink_link import free_udp_ports as free_ports  # noqa: F401
