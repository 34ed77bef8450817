"""Shared fixtures: small fields and the shipped scenario."""

import dataclasses

import pytest

from fire_env.fire_model import FireParams
from fire_env.grid import Grid
from firefleet.scenario import load_scenario


@pytest.fixture(scope='session')
def paper():
    return load_scenario('paper')


def transport_only(**changes) -> FireParams:
    """Fire parameters with the reaction (and with it the cooling, A·C_c) switched off."""
    return dataclasses.replace(FireParams(), heating_rate_Kps=0.0, ignition_x_m=(),
                               ignition_y_m=(), **changes)


@pytest.fixture
def grid_4m_fine():
    return Grid.square(4.0, 0.05)
