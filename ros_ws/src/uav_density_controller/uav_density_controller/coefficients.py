"""Coefficient builders shared by the decentralized and the centralized programs.

Each builder turns the state of a set of drones (measured positions, water, battery) and the
fields on a region into the affine coefficients of one barrier or Lyapunov derivative in the
drones' inputs. The decentralized program calls them on {i} ∪ N_i over the box around those
drones; the centralized one on the whole team over the whole grid. One formula, one place.

CLF (SPEC §2.3), with Φ_j = K * ρ_j = (σ_s²/s²) exp(−|r − x_j|²/(2 s²)), s² = σ_s² + σ_l²,
ρ_w = Σ_j w_j Φ_j and e = ρ_d − ρ_w::

    V = ½ ∫ e²,   V̇ = Σ_j a_j·u_j + b_j f_j + c_j,
    a_j = ∫ e w_j ∇Φ_j,   b_j = −∫ e Φ_j,   c_j = −D_m ∫ e w_j ΔΦ_j

(ρ_d is 0 outside Ω; the terms in ρ_w alone are integrated over the whole plane, in closed
form, so no drone lowers V by carrying water out of Ω — see ``clf_terms``.)

Spatial safety (SPEC §2.4), ρ = Σ_j ρ_j, ρ_j = N(x_j, σ_l² I)::

    h_s = ε − ∫_A ρ²,   ḣ_s = Σ_j 2 u_j·g_j − 2 D_m q_j,
    g_j = ∫_A ρ ∇ρ_j,   q_j = ∫_A ρ Δρ_j

Collision (SPEC §2.6): h_ij = |x_i − x_j|² − d_c², ∇_{x_i} h_ij = 2 (x_i − x_j).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import ndimage

from uav_density_controller.densities import Region, SeparableGaussians, normalisation


@dataclasses.dataclass(frozen=True)
class ClfTerms:
    """V and the coefficients of V̇ = Σ_j a_j·u_j + b_j f_j + c_j; arrays (n, 2) and (n,)."""

    value: float
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray


@dataclasses.dataclass(frozen=True)
class SafetyTerms:
    """h_s and the coefficients of ḣ_s = Σ_j 2 u_j·g_j − 2 D_m q_j; arrays (n, 2) and (n,).

    ``value_before`` is h_s with the previous step's no-fly weight at today's densities (its
    change in time, ``controllers._Program.safety_drift``); NaN when none was given.
    """

    value: float
    g: np.ndarray
    q: np.ndarray
    value_before: float = math.nan


def spray_footprint_sigma(sigma_localization_m: float, spray_sigma_m: float) -> float:
    """s = √(σ_s² + σ_l²), the width of Φ_j = K * ρ_j."""
    return math.hypot(sigma_localization_m, spray_sigma_m)


def clf_terms(region: Region, target: np.ndarray, positions: np.ndarray, water: np.ndarray,
              sigma_localization_m: float, spray_sigma_m: float,
              motion_diffusion_m2ps: float) -> ClfTerms:
    """The wildfire CLF on ``region`` for drones at ``positions`` (n, 2) with tanks ``water`` (n,).

    ``target`` is ρ_d on the region, shape (R, C).
    """
    water = np.asarray(water, dtype=float)
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    s = spray_footprint_sigma(sigma_localization_m, spray_sigma_m)
    amplitude = spray_sigma_m ** 2 / s ** 2
    m = SeparableGaussians(region, positions, s).moments(target)
    # The water's own part, ½∫ρ_w², is integrated over the whole plane, in closed form:
    # ∫ G_j G_k = π s² E_jk, E_jk = exp(−|x_j − x_k|²/(4 s²)). Over Ω alone, a drone could
    # lower V by carrying its water density out through a wall (the boundary term of
    # ∫_Ω Φ_j ∇Φ_j), and the CLF pushed drones with little fire in view into the corners.
    d = positions[:, None, :] - positions[None, :, :]            # x_j − x_k, (n, n, 2)
    dist_sq = np.einsum('jkc,jkc->jk', d, d)
    overlap = amplitude ** 2 * math.pi * s * s * np.exp(-dist_sq / (4.0 * s * s))
    pair = water[:, None] * water * overlap                      # w_j w_k ∫ Φ_j Φ_k
    pull = pair.sum(axis=1)[:, None] * positions - pair @ positions   # Σ_k pair_jk (x_j − x_k)
    return ClfTerms(
        value=(0.5 * float(np.vdot(target, target)) * region.cell_area_m2
               - amplitude * float(water @ m.mass) + 0.5 * float(pair.sum())),
        a=(water * amplitude)[:, None] * m.gradient - pull / (2.0 * s * s),
        b=-amplitude * m.mass + overlap @ water,
        c=-motion_diffusion_m2ps * (water * amplitude * m.laplacian
                                    - (pair * (dist_sq / (4.0 * s ** 4) - 1.0 / (s * s))
                                       ).sum(axis=1)))


def guard_band(unsafe: np.ndarray, cell_m: float, margin_m: float) -> np.ndarray:
    """χ widened by ``margin_m``: χ_δ(r) = max of χ over the disc of radius δ around r.

    The barrier is kept on the MEASURED position x̂; with the true position x = x̂ + e,
    ∫ χ ρ(·; x)² = ∫ χ(r + e) ρ(r; x̂)² ≤ ∫ χ_δ ρ(·; x̂)² whenever |e| ≤ δ, so h_s ≥ 0 on χ_δ
    at the estimate gives h_s ≥ 0 on χ at the truth (for one drone; for several, up to the
    cross terms of drones with different errors). On a grid the disc is the cells whose
    centres lie within δ; the part given (a drone's window) is widened on itself, which the
    window's size (a few σ_l past the densities) makes exact where the densities matter.
    """
    radius = int(math.floor(margin_m / cell_m + 1e-9))
    if radius == 0:
        return unsafe
    offsets = np.arange(-radius, radius + 1) * cell_m
    footprint = offsets[:, None] ** 2 + offsets[None, :] ** 2 <= margin_m ** 2 + 1e-12
    return ndimage.maximum_filter(unsafe, footprint=footprint, mode='constant', cval=0.0)


def safety_terms(region: Region, unsafe: np.ndarray, positions: np.ndarray,
                 sigma_localization_m: float, epsilon: float,
                 before: np.ndarray | None = None) -> SafetyTerms:
    """The spatial-safety CBF on ``region`` for drones at ``positions`` (n, 2).

    ``unsafe`` is the no-fly weight χ on the region, shape (R, C): the indicator of A (bool or
    0/1), or the graded χ_A ≥ 1_A of ``fire_env.regions.unsafe_weight``; ∫_A ρ² becomes ∫ χ ρ².
    ``before``, the previous step's χ on the region, gives ``value_before``.
    """
    rho_j = SeparableGaussians(region, positions, sigma_localization_m)
    norm = normalisation(sigma_localization_m)
    rho = norm * rho_j.total()
    in_unsafe = np.asarray(unsafe, dtype=float) * rho
    m = rho_j.moments(in_unsafe)
    area = region.cell_area_m2
    return SafetyTerms(
        value=epsilon - float(np.vdot(in_unsafe, rho)) * area,
        g=norm * m.gradient,
        q=norm * m.laplacian,
        value_before=math.nan if before is None else
        epsilon - float(np.vdot(np.asarray(before, dtype=float) * rho, rho)) * area)


def drone_epsilon(epsilon: float, share: str, team_size: int, neighbourhood_size: int
                  ) -> float:
    """ε_i, the part of ε that drone i keeps in its share h_i (``safety_share_terms``).

    ``share`` (``controller.safety_share``):

    * 'neighbourhood': ε_i = ε / |N|, N = {i} ∪ N_i (``neighbourhood_size``). Over drones that
      are all within d of one another the shares add up to the paper's decentralized barrier,
      Σ_{k∈N} h_k = ε − ∫ χ ρ_N²: each neighbourhood keeps ε, as in the paper, and a drone
      alone keeps all of it.
    * 'team': ε_i = ε / N (``team_size``): whatever the neighbourhoods, the shares add up to
      the team's barrier, ∫ χ ρ² ≤ ε. Each drone's allowance then shrinks with the team, and
      a team of 10 held off the band D it must spray lost to the fire that teams of 6 put
      out (docs/results.md).
    """
    if share == 'team':
        return epsilon / team_size
    if share == 'neighbourhood':
        return epsilon / neighbourhood_size
    raise ValueError(f'safety share must be neighbourhood or team, got {share!r}')


def safety_share_terms(region: Region, unsafe: np.ndarray, positions: np.ndarray,
                       sigma_localization_m: float, epsilon: float,
                       before: np.ndarray | None = None) -> SafetyTerms:
    """Drone 0's share of the spatial barrier, among the drones at ``positions`` (0 first).

    The team's belief mass in A is a sum of per-drone shares, ∫ χ ρ² = Σ_i ∫ χ ρ_i ρ, and
    drones farther apart than a few σ_l share nothing. Drone i guards its own share over its
    neighbourhood N = {i} ∪ N_i::

        h_i = ε_i − ∫ χ ρ_i ρ_N,   ḣ_i = Σ_k 2 u_k·g_k − 2 D_m q_k,
        g_i = ½ ∫ χ (ρ_N + ρ_i) ∇ρ_i,   g_j = ½ ∫ χ ρ_i ∇ρ_j  (j ∈ N_i)

    (q likewise with Δ), in the same form as the team's barrier so the same rows serve.
    ε_i is ``drone_epsilon``'s. Unlike the paper's h_s,i = ε − ∫ χ ρ_N², a neighbour's own
    mass in A (∫ χ ρ_j²), which drone i can do nothing about, is not in i's barrier: with it,
    a drone far from A beside a neighbour at A's edge was handed a barrier its motion could
    not move (docs/controller.md).
    ``before``, the previous step's χ on the region, gives ``value_before``.
    """
    rho_k = SeparableGaussians(region, positions, sigma_localization_m)
    norm = normalisation(sigma_localization_m)
    rho_own = (norm * rho_k.gy[0])[:, None] * rho_k.gx[0]             # ρ_i
    total = norm * rho_k.total()                                      # ρ_N
    weight = np.asarray(unsafe, dtype=float)
    # Both fields in one product: [0] χ (ρ_N + ρ_i) for drone i's row, [1] χ ρ_i for the rest.
    fields = np.empty((2,) + total.shape)
    own = np.multiply(weight, rho_own, out=fields[1])
    np.multiply(weight, total, out=fields[0])
    fields[0] += own
    m = rho_k.moments(fields)
    g = 0.5 * norm * m.gradient[1]
    q = 0.5 * norm * m.laplacian[1]
    g[0] = 0.5 * norm * m.gradient[0, 0]
    q[0] = 0.5 * norm * m.laplacian[0, 0]
    area = region.cell_area_m2
    return SafetyTerms(
        value=epsilon - float(np.vdot(own, total)) * area, g=g, q=q,
        value_before=math.nan if before is None else
        epsilon - float(np.vdot(np.asarray(before, dtype=float) * rho_own, total)) * area)


def safety_value(region: Region, unsafe: np.ndarray, positions: np.ndarray,
                 sigma_localization_m: float, epsilon: float) -> float:
    """h_s alone (no coefficients): ε − ∫ χ ρ² on ``region``."""
    rho = normalisation(sigma_localization_m) * SeparableGaussians(
        region, positions, sigma_localization_m).total()
    return epsilon - float(np.vdot(np.asarray(unsafe, dtype=float) * rho, rho)) * \
        region.cell_area_m2


def worst_case_neighbour_term(safety: SafetyTerms, neighbours: np.ndarray | slice,
                              max_speed: float, motion_diffusion_m2ps: float) -> float:
    """δ_i = Σ_{j∈N_i} 2 u_max |g_ij| + 2 D_m q_ij: the most any neighbour can lower ḣ_s,i.

    ``neighbours`` selects the rows of ``safety`` that are neighbours (not decision drones): an
    index array, a mask or a slice.
    """
    g = safety.g[neighbours]
    return float(2.0 * max_speed * np.hypot(g[:, 0], g[:, 1]).sum()
                 + 2.0 * motion_diffusion_m2ps * safety.q[neighbours].sum())


def collision_gradient(x_i: np.ndarray, x_j: np.ndarray) -> np.ndarray:
    """∇_{x_i} h_ij = 2 (x_i − x_j); ``x_j`` may be one point (2,) or several (k, 2)."""
    return 2.0 * (np.asarray(x_i, dtype=float) - np.asarray(x_j, dtype=float))


def collision_value(x_i: np.ndarray, x_j: np.ndarray, radius_m: float) -> np.ndarray | float:
    """h_ij = |x_i − x_j|² − d_c², for one x_j (2,) or several (k, 2)."""
    d = np.asarray(x_i, dtype=float) - np.asarray(x_j, dtype=float)
    return (d * d).sum(axis=-1) - radius_m * radius_m
