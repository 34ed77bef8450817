"""Flight layers as altitudes: how the team separates working, flying home and landing.

The programs are 2-D; the separation by altitude the paper suggests after its experiment is
what keeps a drone flying home from the collision rows of the drones at work
(``air_layers``, used by both programs). Over DDS a teammate's layer is read from the altitude
of its pose, so no extra message is needed: drones flying home climb to the transit layer,
the others hold the working layer, and a drone on a pad sits at 0.
"""

from __future__ import annotations

import math
from typing import Iterable

WORKING_ALTITUDE_M = 2.0
TRANSIT_ALTITUDE_M = 3.0
# A pose above this is in the transit layer.
TRANSIT_ABOVE_M = 0.5 * (WORKING_ALTITUDE_M + TRANSIT_ALTITUDE_M)
MAX_CLIMB_MPS = 1.0
# A pose below this is on the ground, on a pad: over DDS a teammate's only sign that it is
# docked (a drone taking off passes it in a tenth of a second at the climb rate).
ON_PAD_BELOW_M = 0.1
# Proportional gain of the altitude hold [1/s].
ALTITUDE_GAIN_PS = 2.0


def at_work(returning: bool, layers: tuple[bool, bool]) -> bool:
    """A drone at work: not flying home, in the working layer only."""
    return not returning and layers == (True, False)


def air_layers(returning: bool, in_transit: bool | None = None,
               held: bool = False) -> tuple[bool, bool]:
    """The layers (working, transit) a drone in the air occupies.

    ``returning``: committed to flying home; ``in_transit``: above ``TRANSIT_ABOVE_M`` now,
    or None where no altitude is known (then a drone is where its commitment puts it). A
    drone that has committed but is still below the transit layer, climbing (``climb_rate``),
    is in both: it avoids the drones at work, which still see it at their altitude, and those
    in transit, which it is about to join.

    ``held``: its climb is held (``transit_clear`` is false: a drone of the transit layer is
    within the collision radius, right above). Then it waits at the working altitude, a
    layer below that drone, and is in the working layer only: it flies on home beneath the
    teammate instead of being pushed ahead of it, and climbs once clear. (Kept in both
    layers, it had to move out from under a teammate flying home over it; in a traced
    10-drone run the teammate's path pushed it away from C for 2.4 s and its battery fell
    below E_min: docs/controller.md, Collision.)
    """
    if in_transit is None:
        return (not returning, bool(returning))
    if returning and not in_transit:
        return (True, not held)
    return (not in_transit, bool(in_transit))


def share_layer(a: tuple[bool, bool], b: tuple[bool, bool]) -> bool:
    """Whether two drones' ``air_layers`` overlap: they must avoid each other."""
    return (a[0] and b[0]) or (a[1] and b[1])


def in_transit(altitude_m: float) -> bool:
    """Whether a pose at this altitude belongs to a drone flying home."""
    return altitude_m > TRANSIT_ABOVE_M


def climb_rate(altitude_m: float, returning: bool, transit_clear: bool = True,
               land: bool = False) -> float:
    """Vertical velocity [m/s, up] that brings a drone to its layer's altitude, or down at
    the climb limit to touch-down where its controller asks it to land and wait (``land``:
    ``StepResult.land``).

    A drone flying home climbs into the transit layer only where it is clear
    (``transit_clear``: no drone of that layer within the collision radius): climbing under a
    teammate already there would put the two inside each other's collision radius at once,
    since until it crosses ``TRANSIT_ABOVE_M`` the teammate does not count it as a drone of
    its layer. Until then it waits at the working altitude.
    """
    if land:
        return -MAX_CLIMB_MPS
    if returning and not transit_clear and altitude_m <= TRANSIT_ABOVE_M:
        target = WORKING_ALTITUDE_M
    else:
        target = TRANSIT_ALTITUDE_M if returning else WORKING_ALTITUDE_M
    return max(-MAX_CLIMB_MPS, min(MAX_CLIMB_MPS, ALTITUDE_GAIN_PS * (target - altitude_m)))


def on_pad(altitude_m: float) -> bool:
    """Whether a pose at this altitude belongs to a drone on its pad (docked)."""
    return altitude_m < ON_PAD_BELOW_M


def transit_clear(position_m, others: Iterable[tuple[object, bool]], radius_m: float) -> bool:
    """Whether no drone of the transit layer is within ``radius_m`` (horizontally) of
    ``position_m`` (``climb_rate``); ``others``: (position, in the transit layer) of the
    other drones."""
    return _none_within(position_m, others, radius_m)


def pad_clear(position_m, others: Iterable[tuple[object, bool]], radius_m: float) -> bool:
    """Whether a drone on its pad at ``position_m`` may take off: no teammate in the air
    below the transit layer (taking off, landing or at work) within ``radius_m``
    horizontally. ``others``: (position, in the air below the transit layer).

    Drones dock where they enter C, so two that fly home together (one beneath the other,
    ``air_layers``) dock a few decimetres apart and are charged within a fraction of a
    second of each other: rising together, they met just outside C, inside each other's
    physical size (docs/controller.md, Collision). The one that would follow waits on its
    pad until the other has flown clear.
    """
    return _none_within(position_m, others, radius_m)


def _none_within(position_m, others: Iterable[tuple[object, bool]], radius_m: float) -> bool:
    x, y = (float(v) for v in position_m)
    return not any(flagged and math.hypot(float(p[0]) - x, float(p[1]) - y) < radius_m
                   for p, flagged in others)
