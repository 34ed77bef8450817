"""Every coefficient of the programs against finite differences and closed forms.

The CLF and safety builders predict V̇ and ḣ_s as affine functions of (u_i, f_i) and of the
motion diffusion D_m. Moving one drone by u·dt, changing its water by f·dt, or letting its
density diffuse for dt (σ_l² → σ_l² + 2 D_m dt) must change V and h_s by the predicted amount,
up to O(dt²); central differences cancel the second-order term, so the check holds to 0.1 %.
"""

import math

import numpy as np
import pytest

from fire_env.grid import Grid
from uav_density_controller.coefficients import (clf_terms, drone_epsilon, guard_band,
                                                 safety_share_terms, safety_terms,
                                                 safety_value, spray_footprint_sigma)
from uav_density_controller.densities import Region, SeparableGaussians, normalisation

from controller_kit import ring_fire, unsafe_of
from uav_density_controller.target import target_density

SIGMA_L, SIGMA_S, D_M = 0.15, 0.15, 0.001
DT = 1e-4
REL = 1e-3


@pytest.fixture(scope='module')
def world(paper):
    grid = Grid.square(4.0, 0.05)
    temperature = ring_fire(grid)
    target = target_density(temperature, 1.0, 300.0, paper.regions, paper.controller)
    return grid, temperature, target, unsafe_of(paper, temperature)


POSITIONS = np.array([[0.55, 0.1], [-0.2, 0.55], [0.42, 0.4]])   # near the band D
WATER = np.array([0.8, 0.5, 1.0])


def clf_value(grid, target, positions, water, sigma_l=SIGMA_L):
    return clf_terms(Region.whole(grid), target, positions, water, sigma_l, SIGMA_S,
                     D_M).value




@pytest.mark.parametrize('drone', [0, 1, 2])
@pytest.mark.parametrize('u', [(0.3, -0.2), (-0.1, 0.4)])
def test_clf_velocity_coefficient_predicts_the_change_of_v(world, drone, u):
    grid, _, target, _ = world
    terms = clf_terms(Region.whole(grid), target, POSITIONS, WATER, SIGMA_L, SIGMA_S, D_M)
    ahead, behind = POSITIONS.copy(), POSITIONS.copy()
    ahead[drone] += np.array(u) * DT
    behind[drone] -= np.array(u) * DT
    change = 0.5 * (clf_value(grid, target, ahead, WATER) - clf_value(grid, target, behind,
                                                                       WATER))
    predicted = terms.a[drone] @ np.array(u) * DT
    assert change == pytest.approx(predicted, rel=REL)


@pytest.mark.parametrize('drone', [0, 1, 2])
def test_clf_flow_coefficient_predicts_the_change_of_v(world, drone):
    grid, _, target, _ = world
    terms = clf_terms(Region.whole(grid), target, POSITIONS, WATER, SIGMA_L, SIGMA_S, D_M)
    flow = 0.2
    more, less = WATER.copy(), WATER.copy()
    more[drone] += flow * DT           # ẇ_i = f_i inside the CLF (SPEC §2.3)
    less[drone] -= flow * DT
    change = 0.5 * (clf_value(grid, target, POSITIONS, more)
                    - clf_value(grid, target, POSITIONS, less))
    assert change == pytest.approx(terms.b[drone] * flow * DT, rel=REL)
    assert terms.b[drone] < 0          # near the fire, delivering water lowers V


def test_clf_diffusion_coefficient_predicts_the_spreading_of_the_densities(world):
    """D_m Δρ_i spreads ρ_i like the heat kernel: σ_l² grows by 2 D_m dt."""
    grid, _, target, _ = world
    terms = clf_terms(Region.whole(grid), target, POSITIONS, WATER, SIGMA_L, SIGMA_S, D_M)
    dt = 0.01
    wider = math.sqrt(SIGMA_L ** 2 + 2 * D_M * dt)
    narrower = math.sqrt(SIGMA_L ** 2 - 2 * D_M * dt)
    change = 0.5 * (clf_value(grid, target, POSITIONS, WATER, sigma_l=wider)
                    - clf_value(grid, target, POSITIONS, WATER, sigma_l=narrower))
    assert change == pytest.approx(np.sum(terms.c) * dt, rel=REL)


# The team's barrier h_s = ε − ∫χρ², and drone 0's share h_0 = ε − ∫χ ρ_0 ρ_N (decentralized),
# which moves with every drone of its neighbourhood.
SAFETY_BUILDERS = {'team': safety_terms, 'share': safety_share_terms}


def safety_of(kind, grid, unsafe, positions, sigma_l=SIGMA_L):
    return SAFETY_BUILDERS[kind](Region.whole(grid), unsafe, positions, sigma_l, 0.01).value


@pytest.mark.parametrize('kind', SAFETY_BUILDERS)
@pytest.mark.parametrize('drone', [0, 1, 2])
@pytest.mark.parametrize('u', [(0.3, -0.2), (-0.4, 0.1)])
def test_safety_velocity_coefficient_predicts_the_change_of_h(world, kind, drone, u):
    grid, _, _, unsafe = world
    terms = SAFETY_BUILDERS[kind](Region.whole(grid), unsafe, POSITIONS, SIGMA_L, 0.01)
    ahead, behind = POSITIONS.copy(), POSITIONS.copy()
    ahead[drone] += np.array(u) * DT
    behind[drone] -= np.array(u) * DT
    change = 0.5 * (safety_of(kind, grid, unsafe, ahead) - safety_of(kind, grid, unsafe, behind))
    assert change == pytest.approx(2.0 * terms.g[drone] @ np.array(u) * DT, rel=REL)


@pytest.mark.parametrize('kind', SAFETY_BUILDERS)
def test_safety_diffusion_coefficient_predicts_the_spreading(world, kind):
    grid, _, _, unsafe = world
    terms = SAFETY_BUILDERS[kind](Region.whole(grid), unsafe, POSITIONS, SIGMA_L, 0.01)
    dt = 0.01
    wider = math.sqrt(SIGMA_L ** 2 + 2 * D_M * dt)
    narrower = math.sqrt(SIGMA_L ** 2 - 2 * D_M * dt)
    # ρ stays normalised while it spreads, exactly the Fokker–Planck diffusion term.
    change = 0.5 * (safety_of(kind, grid, unsafe, POSITIONS, sigma_l=wider)
                    - safety_of(kind, grid, unsafe, POSITIONS, sigma_l=narrower))
    assert change == pytest.approx(-2.0 * D_M * np.sum(terms.q) * dt, rel=REL)


def test_closed_form_derivatives_match_grid_differences():
    """∇G and ΔG from the separable closed forms against central differences on a fine grid."""
    grid = Grid.square(2.0, 0.005)
    sigma, h = 0.15, grid.cell_m
    g = SeparableGaussians(Region.whole(grid), np.array([[0.123, -0.07]]), sigma)
    field = g.total()
    dx, dy = g.dx[0][None, :], g.dy[0][:, None]
    c = (slice(1, -1), slice(1, -1))
    grad_x = (field[1:-1, 2:] - field[1:-1, :-2]) / (2 * h)
    grad_y = (field[2:, 1:-1] - field[:-2, 1:-1]) / (2 * h)
    lap = (field[1:-1, 2:] + field[1:-1, :-2] + field[2:, 1:-1] + field[:-2, 1:-1]
           - 4 * field[1:-1, 1:-1]) / h ** 2
    closed_x = (-dx / sigma ** 2 * field)[c]
    closed_y = (-dy / sigma ** 2 * field)[c]
    closed_lap = (((dx ** 2 + dy ** 2) / sigma ** 4 - 2 / sigma ** 2) * field)[c]
    # Second-order differences: errors ~ (h/σ)² ≈ 1e-3 of the peak.
    for numeric, closed in ((grad_x, closed_x), (grad_y, closed_y), (lap, closed_lap)):
        assert np.abs(numeric - closed).max() < 2e-3 * np.abs(closed).max()


def test_moments_equal_direct_sums_of_the_closed_forms():
    grid = Grid.square(3.0, 0.05)
    region = Region.whole(grid)
    rng = np.random.default_rng(3)
    f = rng.normal(size=grid.shape)
    centres = np.array([[0.2, 0.3], [-0.7, 0.4]])
    sigma = 0.2
    g = SeparableGaussians(region, centres, sigma)
    m = g.moments(f)
    x, y = np.meshgrid(region.x, region.y)
    for j, (cx, cy) in enumerate(centres):
        gj = np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * sigma ** 2))
        area = grid.cell_area_m2
        assert m.mass[j] == pytest.approx(np.sum(f * gj) * area, rel=1e-10)
        assert m.grad_x[j] == pytest.approx(np.sum(f * -(x - cx) / sigma ** 2 * gj) * area,
                                            rel=1e-10)
        assert m.grad_y[j] == pytest.approx(np.sum(f * -(y - cy) / sigma ** 2 * gj) * area,
                                            rel=1e-10)
        lap = (((x - cx) ** 2 + (y - cy) ** 2) / sigma ** 4 - 2 / sigma ** 2) * gj
        assert m.laplacian[j] == pytest.approx(np.sum(f * lap) * area, rel=1e-10)


def test_densities_are_normalised_in_2d_and_phi_is_the_convolution():
    grid = Grid.square(4.0, 0.02)
    region = Region.whole(grid)
    rho = normalisation(SIGMA_L) * SeparableGaussians(region, np.zeros((1, 2)),
                                                      SIGMA_L).total()
    assert rho.sum() * grid.cell_area_m2 == pytest.approx(1.0, rel=1e-6)
    # Φ = K * ρ by direct summation at a few points, against the closed form.
    s = spray_footprint_sigma(SIGMA_L, SIGMA_S)
    x, y = np.meshgrid(region.x, region.y)
    for px, py in [(0.0, 0.0), (0.2, -0.1), (-0.31, 0.05)]:
        kernel = np.exp(-((x - px) ** 2 + (y - py) ** 2) / (2 * SIGMA_S ** 2))
        direct = np.sum(kernel * rho) * grid.cell_area_m2
        closed = SIGMA_S ** 2 / s ** 2 * math.exp(-(px ** 2 + py ** 2) / (2 * s ** 2))
        assert direct == pytest.approx(closed, rel=1e-6)


def test_a_decentralized_window_gives_the_same_coefficients_as_the_whole_grid(world):
    """Integrals over the box around the drones equal those over Ω (the cost saving is free)."""
    grid, _, target, unsafe = world
    whole = Region.whole(grid)
    box = Region.around(grid, POSITIONS, 4.0 * spray_footprint_sigma(SIGMA_L, SIGMA_S))
    assert box.shape[0] * box.shape[1] < grid.nx * grid.ny
    a = safety_terms(whole, unsafe, POSITIONS, SIGMA_L, 0.01)
    b = safety_terms(box, box.take(unsafe), POSITIONS, SIGMA_L, 0.01)
    np.testing.assert_allclose(b.g, a.g, rtol=1e-6, atol=1e-9)
    assert b.value == pytest.approx(a.value, abs=1e-9)
    # A drone's share carries its own density: the cells within reach of it alone suffice.
    own = Region.around(grid, POSITIONS[:1], 4.0 * spray_footprint_sigma(SIGMA_L, SIGMA_S))
    sa = safety_share_terms(whole, unsafe, POSITIONS, SIGMA_L, 0.01)
    sb = safety_share_terms(own, own.take(unsafe), POSITIONS, SIGMA_L, 0.01)
    assert own.shape[0] * own.shape[1] < box.shape[0] * box.shape[1]
    np.testing.assert_allclose(sb.g, sa.g, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(sb.q, sa.q, rtol=1e-6, atol=1e-8)
    assert sb.value == pytest.approx(sa.value, abs=1e-9)
    ca = clf_terms(whole, target, POSITIONS, WATER, SIGMA_L, SIGMA_S, D_M)
    cb = clf_terms(box, box.take(target), POSITIONS, WATER, SIGMA_L, SIGMA_S, D_M)
    np.testing.assert_allclose(cb.a, ca.a, rtol=1e-4, atol=1e-8)
    np.testing.assert_allclose(cb.b, ca.b, rtol=1e-4, atol=1e-8)


def test_a_drones_part_of_epsilon_by_neighbourhood_or_by_team():
    assert drone_epsilon(0.01, 'neighbourhood', 10, 3) == pytest.approx(0.01 / 3)
    assert drone_epsilon(0.01, 'neighbourhood', 10, 1) == pytest.approx(0.01)   # alone: all
    assert drone_epsilon(0.01, 'team', 10, 3) == pytest.approx(0.01 / 10)
    with pytest.raises(ValueError, match='neighbourhood or team'):
        drone_epsilon(0.01, 'everyone', 10, 3)


def test_the_shares_add_up_to_the_team_barrier_and_the_value_helpers_agree(world):
    """Σ_i (ε_i − ∫χ ρ_i ρ) = N ε_i − ∫χ ρ² when every drone neighbours every other: with
    neighbourhood parts (ε_i = ε/3 for three drones) the paper's h_s,i = ε − ∫χ ρ_N²."""
    grid, _, _, unsafe = world
    region = Region.whole(grid)
    shares = [safety_share_terms(region, unsafe, np.roll(POSITIONS, -k, axis=0), SIGMA_L,
                                 drone_epsilon(0.01, 'neighbourhood', 10, 3)).value
              for k in range(3)]
    team = safety_terms(region, unsafe, POSITIONS, SIGMA_L, 0.01).value
    assert sum(shares) == pytest.approx(team, rel=1e-9)
    assert safety_value(region, unsafe, POSITIONS, SIGMA_L, 0.01) == pytest.approx(team)
    # value_before: the same barrier with another weight, at the same densities.
    half = 0.5 * np.asarray(unsafe, dtype=float)
    assert safety_terms(region, unsafe, POSITIONS, SIGMA_L, 0.01, half).value_before == \
        pytest.approx(safety_value(region, half, POSITIONS, SIGMA_L, 0.01))
    share_before = safety_share_terms(region, unsafe, POSITIONS, SIGMA_L, 0.01, half)
    assert share_before.value_before == pytest.approx(
        safety_share_terms(region, half, POSITIONS, SIGMA_L, 0.01).value)


@pytest.mark.parametrize('margin', [0.05, 0.1, 0.15, 0.2])
def test_the_guard_band_keeps_h_nonnegative_at_every_true_position_within_the_margin(world,
                                                                                      margin):
    """h on χ widened by δ at the estimate bounds h on χ at the truth for every error |e| ≤ δ
    (errors on the grid's lattice, where the densities' samples translate exactly)."""
    grid, _, _, unsafe = world
    region = Region.whole(grid)
    guarded = guard_band(unsafe.astype(float), grid.cell_m, margin)
    assert (guarded >= unsafe).all() and guarded.max() <= 1.0
    k = int(round(margin / grid.cell_m))
    errors = [np.array([dx, dy]) * grid.cell_m for dx in range(-k, k + 1)
              for dy in range(-k, k + 1) if (dx * dx + dy * dy) * grid.cell_m ** 2
              <= margin ** 2 + 1e-12]
    assert len(errors) > 1
    for x_hat in POSITIONS:
        at_estimate = safety_value(region, guarded, x_hat[None, :], SIGMA_L, 0.0)
        for e in errors:
            at_truth = safety_value(region, unsafe, (x_hat + e)[None, :], SIGMA_L, 0.0)
            assert at_truth >= at_estimate - 1e-12
    # A margin below one cell widens nothing.
    assert guard_band(unsafe, grid.cell_m, 0.5 * grid.cell_m) is unsafe
