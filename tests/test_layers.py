"""Flight layers as altitudes: climbing to the transit layer only where it is clear."""

import pytest

from uav_density_controller.layers import (MAX_CLIMB_MPS, TRANSIT_ALTITUDE_M,
                                           WORKING_ALTITUDE_M, air_layers, climb_rate,
                                           in_transit, on_pad, pad_clear, share_layer,
                                           transit_clear)


def test_a_drone_climbs_to_its_layer_and_holds_it():
    assert climb_rate(WORKING_ALTITUDE_M, returning=True) == pytest.approx(MAX_CLIMB_MPS)
    assert climb_rate(TRANSIT_ALTITUDE_M, returning=True) == 0.0
    assert climb_rate(WORKING_ALTITUDE_M, returning=False) == 0.0
    assert climb_rate(TRANSIT_ALTITUDE_M, returning=False) < 0.0
    assert in_transit(TRANSIT_ALTITUDE_M) and not in_transit(WORKING_ALTITUDE_M)
    # Asked to land where it is and wait: down at the climb limit, whatever its layer.
    assert climb_rate(TRANSIT_ALTITUDE_M, returning=True, land=True) == -MAX_CLIMB_MPS
    assert climb_rate(0.5, returning=False, transit_clear=False, land=True) == -MAX_CLIMB_MPS


def test_a_drone_flying_home_waits_below_a_teammate_of_the_transit_layer():
    above = [((0.3, 0.0), True)]
    assert not transit_clear((0.0, 0.0), above, radius_m=0.7)
    assert transit_clear((0.0, 0.0), [((0.3, 0.0), False)], radius_m=0.7)   # working layer
    assert transit_clear((0.0, 0.0), [((0.8, 0.0), True)], radius_m=0.7)    # far enough
    assert climb_rate(WORKING_ALTITUDE_M, True, transit_clear=False) == 0.0
    # Once in the transit layer it stays there, clear or not.
    assert climb_rate(TRANSIT_ALTITUDE_M, True, transit_clear=False) == 0.0


def test_a_drone_on_its_pad_takes_off_only_with_no_teammate_in_the_air_over_it():
    """Teammates flagged as in the air below the transit layer block a take-off within the
    radius; one in transit (flagged False by the caller) does not; a pose at 0 is a pad."""
    assert not pad_clear((0.0, 0.0), [((0.2, 0.1), True)], radius_m=0.7)
    assert pad_clear((0.0, 0.0), [((0.2, 0.1), False)], radius_m=0.7)
    assert pad_clear((0.0, 0.0), [((0.71, 0.0), True)], radius_m=0.7)
    assert on_pad(0.0) and not on_pad(WORKING_ALTITUDE_M)


@pytest.mark.parametrize('returning, up, layers', [
    (False, None, (True, False)),    # no altitude: the commitment is the layer
    (True, None, (False, True)),
    (False, False, (True, False)),   # at work
    (True, False, (True, True)),     # committed, still below the transit layer: both
    (True, True, (False, True)),     # in transit
    (False, True, (False, True)),    # up there, whatever it has decided: where it is
])
def test_the_layers_a_drone_occupies(returning, up, layers):
    assert air_layers(returning, up) == layers


def test_drones_avoid_each_other_where_their_layers_meet():
    working, transit, climbing = (True, False), (False, True), (True, True)
    assert share_layer(working, working) and share_layer(transit, transit)
    assert not share_layer(working, transit) and not share_layer(transit, working)
    assert share_layer(climbing, working) and share_layer(climbing, transit)
