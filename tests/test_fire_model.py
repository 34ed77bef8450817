"""The fire PDE against analytic solutions, and its guarantees (bounds, water, boundaries)."""

import dataclasses
import math

import numpy as np
import pytest

from fire_env.fire_model import SPRAY_CUTOFF_SIGMAS, FireField, FireParams, WindField
from fire_env.grid import Grid
from fire_env.params import ParameterError

from conftest import transport_only

AMBIENT = 300.0


def gaussian_bump(grid, x0, y0, sigma, amplitude):
    x, y = np.meshgrid(grid.x_centres, grid.y_centres)
    return AMBIENT + amplitude * np.exp(-((x - x0) ** 2 + (y - y0) ** 2) / (2 * sigma ** 2))


def test_diffusion_matches_the_heat_kernel(grid_4m_fine):
    """A Gaussian bump under η Δ spreads as the 2-D heat kernel: σ² → σ² + 2ηt."""
    eta, sigma0, amplitude, t_end = 0.016, 0.2, 100.0, 5.0
    field = FireField(grid_4m_fine, transport_only(diffusivity_m2ps=eta))
    field.set_temperature(gaussian_bump(grid_4m_fine, 0.0, 0.0, sigma0, amplitude))
    for _ in range(int(round(t_end / 0.05))):
        field.advance(0.05)
    s2 = sigma0 ** 2 + 2 * eta * t_end
    expected = gaussian_bump(grid_4m_fine, 0.0, 0.0, math.sqrt(s2), amplitude * sigma0 ** 2 / s2)
    error = np.abs(field.temperature - expected).max()
    # Measured 0.007 K of a 100 K bump (Δ = 0.05 m); a 10 % error in η would give ~1 K.
    assert error < 1e-3 * amplitude
    peak_expected = amplitude * sigma0 ** 2 / s2
    assert field.excess_K.max() == pytest.approx(peak_expected, rel=0.01)


def test_zero_flux_boundary_conserves_heat():
    """With diffusion alone and zero-flux walls, no heat leaves the domain."""
    grid = Grid.square(2.0, 0.1)
    field = FireField(grid, transport_only(diffusivity_m2ps=0.05))
    field.set_temperature(gaussian_bump(grid, 0.8, -0.9, 0.15, 400.0))   # against a wall
    total0, peak0 = field.excess_K.sum(), field.excess_K.max()
    for _ in range(200):
        field.advance(0.05)
    assert field.excess_K.sum() == pytest.approx(total0, rel=1e-12)
    assert field.excess_K.max() < 0.1 * peak0       # it did spread


@pytest.mark.parametrize('wind', [(0.3, 0.2), (-0.25, 0.0), (0.0, -0.4)])
def test_advection_moves_a_blob_at_the_wind_velocity(wind):
    grid = Grid.square(4.0, 0.05)
    field = FireField(grid, transport_only(diffusivity_m2ps=0.0, wind_mps=wind))
    start = (-0.6 * np.sign(wind[0]), -0.6 * np.sign(wind[1]))
    field.set_temperature(gaussian_bump(grid, *start, 0.15, 200.0))
    x, y = np.meshgrid(grid.x_centres, grid.y_centres)

    def centroid():
        w = field.excess_K
        return np.array([(w * x).sum() / w.sum(), (w * y).sum() / w.sum()])

    c0 = centroid()
    t_end = 3.0
    for _ in range(60):
        field.advance(0.05)
    moved = centroid() - c0
    expected = np.array(wind) * t_end
    assert np.linalg.norm(moved - expected) < 0.02 * np.linalg.norm(expected)
    angle = math.degrees(math.atan2(moved[1], moved[0]) - math.atan2(wind[1], wind[0]))
    assert abs((angle + 180) % 360 - 180) < 1.0


def test_uniform_per_cell_wind_equals_uniform_wind(paper):
    grid = paper.grid
    uniform = FireField(grid, dataclasses.replace(paper.fire, wind_mps=(0.2, -0.1)))
    array = np.stack([np.full(grid.shape, 0.2), np.full(grid.shape, -0.1)])
    per_cell = FireField(grid, paper.fire, WindField.from_array(array, grid))
    for _ in range(100):
        uniform.advance(0.05)
        per_cell.advance(0.05)
    np.testing.assert_allclose(per_cell.temperature, uniform.temperature, rtol=0, atol=1e-9)


def test_wind_field_is_checked():
    grid = Grid.square(4.0, 0.1)
    with pytest.raises(ParameterError, match=r'shape \(2, 40, 40\)'):
        WindField.from_array(np.zeros((2, 40, 39)), grid)
    bad = np.zeros((2, 40, 40))
    bad[1, 3, 4] = np.nan
    with pytest.raises(ParameterError, match='non-finite'):
        WindField.from_array(bad, grid)


def test_spray_cools_exactly_where_it_lands_and_nowhere_else():
    """With transport and reaction off, water is the only term: ΔT = −κ f dt K(r, x)."""
    grid = Grid.square(4.0, 0.1)
    params = transport_only(diffusivity_m2ps=0.0, spray_sigma_m=0.2, spray_cooling_K=500.0)
    field = FireField(grid, params)
    field.set_temperature(np.full(grid.shape, 800.0))
    x0, y0, flow, dt = 0.35, -0.25, 0.1, 1.0    # a cell centre
    field.advance(dt, sprays=[(x0, y0, flow)])
    x, y = np.meshgrid(grid.x_centres, grid.y_centres)
    dist = np.hypot(x - x0, y - y0)
    kernel = np.exp(-dist ** 2 / (2 * 0.2 ** 2))
    drop = 800.0 - field.temperature
    reach = SPRAY_CUTOFF_SIGMAS * 0.2
    near = (np.abs(x - x0) <= reach) & (np.abs(y - y0) <= reach)
    np.testing.assert_allclose(drop[near], 500.0 * flow * dt * kernel[near], rtol=1e-9, atol=1e-9)
    assert np.all(drop[~near] == 0.0)
    assert drop.max() == pytest.approx(50.0, rel=0.05)


def test_water_never_cools_below_ambient_nor_touches_ambient_cells():
    grid = Grid.square(4.0, 0.1)
    field = FireField(grid, transport_only(diffusivity_m2ps=0.0))
    hot = gaussian_bump(grid, 0.0, 0.0, 0.1, 500.0)
    hot[hot < AMBIENT + 1.0] = AMBIENT
    field.set_temperature(hot)
    field.advance(1.0, sprays=[(0.0, 0.0, 50.0), (0.05, 0.0, 50.0), (-1.9, 1.9, 1.0)])
    assert field.temperature.min() == AMBIENT
    assert np.all(field.temperature[hot == AMBIENT] == AMBIENT)
    assert field.temperature.max() == AMBIENT   # enough water to put it all out


def test_spray_outside_the_domain_and_bad_sprays():
    grid = Grid.square(4.0, 0.1)
    field = FireField(grid, FireParams())
    field.advance(0.05, sprays=[(50.0, 50.0, 1.0)])       # lands nowhere: a no-op
    for bad in [(math.nan, 0.0, 0.1), (0.0, 0.0, -0.1), (0.0, 0.0, math.inf)]:
        with pytest.raises(ValueError, match=r'sprays\[0\]'):
            field.advance(0.05, sprays=[bad])
    for dt in (0.0, -0.05, math.nan, math.inf):
        with pytest.raises(ValueError, match='dt_s'):
            field.advance(dt)


EXTREMES = [
    dict(),
    dict(diffusivity_m2ps=1.0),
    dict(wind_mps=(20.0, -15.0)),
    dict(heating_rate_Kps=15034.4, fuel_burn_rate_ps=13.0),
    dict(diffusivity_m2ps=0.5, wind_mps=(-8.0, 8.0), heating_rate_Kps=15034.4,
         cooling_coefficient_per_K=1e-3),
]


@pytest.mark.parametrize('changes', EXTREMES, ids=lambda c: ','.join(c) or 'paper')
def test_bounded_at_the_largest_step_and_extreme_coefficients(paper, changes):
    """T in [T_a, T_max(0) + A/C_s] and S in [0, 1], non-increasing, at dt = 1 s."""
    params = dataclasses.replace(paper.fire, **changes)
    field = FireField(paper.grid, params)
    bound = field.temperature.max() + params.heating_rate_Kps / params.fuel_burn_rate_ps
    fuel_before = field.fuel.copy()
    for _ in range(15):
        field.advance(1.0, sprays=[(0.0, 0.0, 0.5)])
        assert np.all(np.isfinite(field.excess_K)) and np.all(np.isfinite(field.fuel))
        assert field.temperature.min() >= AMBIENT
        assert field.temperature.max() <= bound
        assert field.fuel.min() >= 0.0 and field.fuel.max() <= 1.0
        assert np.all(field.fuel <= fuel_before)
        fuel_before = field.fuel.copy()


def test_a_large_step_agrees_with_small_steps(paper):
    """The sub-stepping makes a 0.5 s step close to ten 0.05 s steps."""
    big, small = FireField(paper.grid, paper.fire), FireField(paper.grid, paper.fire)
    for _ in range(20):
        big.advance(0.5)
        for _ in range(10):
            small.advance(0.05)
    assert big.time_s == pytest.approx(small.time_s)
    assert np.abs(big.temperature - small.temperature).mean() < 10.0
    assert np.abs(big.fuel - small.fuel).mean() < 0.02


def test_substeps_follow_the_stability_limit():
    grid = Grid.square(4.0, 0.05)
    field = FireField(grid, transport_only(diffusivity_m2ps=0.016, wind_mps=(0.5, 0.0)))
    h = 0.05 / field.substeps(0.05)
    weights = 4 * 0.016 * h / 0.05 ** 2 + 0.5 * h / 0.05
    assert weights <= 0.5 + 1e-12
    assert field.substeps(0.05) == math.ceil(0.05 / field.max_substep_s)


def test_the_no_fly_weight_covers_a_and_ramps_up_below_it(paper):
    from fire_env.regions import unsafe_region, unsafe_weight
    thr = paper.regions
    temperature = np.array([300.0, thr.unsafe_K - thr.unsafe_ramp_K, thr.unsafe_K - 0.5 *
                            thr.unsafe_ramp_K, thr.unsafe_K, 1200.0])
    weight = unsafe_weight(temperature, thr)
    np.testing.assert_allclose(weight, [0.0, 0.0, 0.5, 1.0, 1.0])
    assert np.all(weight >= unsafe_region(temperature, thr))    # χ ≥ 1_A


def test_cleared_ground_does_not_burn(paper):
    fire = dataclasses.replace(paper.fire, clearing_x_m=(0.5,), clearing_y_m=(-0.4,),
                               clearing_radius_m=(0.5,))
    cleared, fuelled = FireField(paper.grid, fire), FireField(paper.grid, paper.fire)
    row, col = paper.grid.index_of(0.5, -0.4)
    assert cleared.fuel[row, col] == 0.0 and fuelled.fuel[row, col] == 1.0
    for _ in range(10):
        cleared.advance(0.05)
        fuelled.advance(0.05)
    # The ignition there has nothing to burn: it only cools and spreads its heat.
    assert cleared.temperature[row, col] < fuelled.temperature[row, col] - 100.0
    assert cleared.fuel[row, col] == 0.0 and fuelled.fuel[row, col] < 1.0


def test_clearing_lists_must_match(paper):
    with pytest.raises(ParameterError, match='clearing_radius_m must have the same length'):
        dataclasses.replace(paper.fire, clearing_x_m=(0.5, 1.0), clearing_y_m=(0.0, 0.0))
