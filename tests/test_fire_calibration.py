"""The paper's default scenario: calibration of the uncontrolled fire, and grid refinement."""

import dataclasses

import numpy as np
import pytest

from fire_env.grid import GridParams
from firefleet.simulate import simulate


@pytest.fixture(scope='module')
def baseline(paper):
    return simulate(paper, controller='none', duration_s=60.0)


def test_uncontrolled_fire_dies_of_fuel_exhaustion_at_45_s(baseline):
    """The paper: with no drones the fire burns the forest down and dies after about 45 s."""
    assert 42.0 <= baseline['extinction_time_s'] <= 48.0
    assert baseline['burned_fraction'] > 0.99          # it died because the fuel ran out
    area = np.array(baseline['series']['fire_area_m2'])
    t = np.array(baseline['series']['time_s'])
    assert np.all(area[t >= baseline['extinction_time_s']] == 0.0)   # and stays dead


def test_regions_are_nested_as_documented(paper):
    """A (burning core) inside F inside {T ≥ T_low}; D is the band from T_low to T_high."""
    r = paper.regions
    assert paper.fire.ambient_temperature_K < r.deploy_low_K < r.ignite_K < r.unsafe_K


def test_grid_refinement_keeps_the_fire_area_curve(paper, baseline):
    """Δ = 0.05 m against Δ = 0.1 m: the same fire within 0.5 m² (3 % of Ω) on average."""
    fine = dataclasses.replace(paper, grid_params=GridParams(side_m=4.0, cell_m=0.05))
    result = simulate(fine, controller='none', duration_s=60.0)
    coarse_area = np.array(baseline['series']['fire_area_m2'])
    fine_area = np.array(result['series']['fire_area_m2'])
    assert np.abs(coarse_area - fine_area).mean() < 0.5
    assert result['extinction_time_s'] == pytest.approx(baseline['extinction_time_s'], abs=1.0)
    assert result['peak_time_s'] == pytest.approx(baseline['peak_time_s'], abs=1.0)
    assert result['peak_fire_area_m2'] == pytest.approx(baseline['peak_fire_area_m2'], rel=0.05)


@pytest.mark.parametrize('time_s', [2.0, 5.0, 10.0])
def test_deployment_band_hugs_the_burning_core_while_the_fire_spreads(paper, time_s):
    """D lies at the fire's edge: a thin band along A (95 % of it within 0.4 m), across F's rim."""
    from scipy.ndimage import distance_transform_edt

    from fire_env.fire_model import FireField
    from fire_env.regions import active_fire, deployment_band, unsafe_region

    field = FireField(paper.grid, paper.fire)
    for _ in range(int(round(time_s / paper.run.dt_s))):
        field.advance(paper.run.dt_s)
    t = field.temperature
    band, core, fire = (deployment_band(t, paper.regions), unsafe_region(t, paper.regions),
                        active_fire(t, paper.regions))
    assert band.any() and core.any()
    distance_to_core = distance_transform_edt(~core) * paper.grid.cell_m
    assert np.percentile(distance_to_core[band], 95) <= 0.4
    assert distance_to_core[band].max() <= 0.6
    assert band.sum() < 0.25 * band.size
    assert (band & fire).any() and (band & ~fire).any()
    assert not (core & ~fire).any()                    # A ⊂ F
