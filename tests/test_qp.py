"""Both QP backends against an independent exact second-order-cone program (Clarabel).

OSQP's backend replaces the speed disc |u| ≤ u_max and the energy disc |u − u_c| ≤ R by
inscribed 16-gons, a safe inner approximation: its answer must satisfy the exact discs, and its
cost may exceed the exact optimum only by what the polygons cut off. The Clarabel backend keeps
the discs exact and must reach the optimum itself. Over 300 random instances of the
decentralized program (16-gons): no answer leaves a disc; the cost gap to Clarabel's optimum is
at most 10 %, its median below 0.5 % and its 90th percentile below 1 % (measured: 0.0 %,
0.26 %, worst 7.4 %: the worst cases are optima on a disc's rim between two polygon vertices,
where the CLF slack is the whole cost).
"""

import dataclasses
import math

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp

from uav_density_controller.qp import QPData, QPSettings, TeamQP

SETTINGS = QPSettings(flow_weight=20.0, clf_slack_weight=100.0, energy_slack_weight=1e3,
                      safety_slack_weight=1e4, polygon_sides=16, solver='osqp')
EXACT = dataclasses.replace(SETTINGS, solver='clarabel')
U_MAX = 0.5
ROWS = 4


def random_instance(rng):
    """A feasible decentralized program: u = 0 meets every row except, maybe, the energy disc."""
    centre = rng.normal(scale=0.3, size=2)
    radius = float(np.hypot(*centre)) + rng.uniform(0.05, 0.6)     # the disc holds u = 0
    d = rng.normal(size=(ROWS, 2))
    used = rng.uniform(size=ROWS) < 0.5
    return QPData(
        clf_a=rng.normal(scale=0.3, size=(1, 2)), clf_b=np.array([-abs(rng.normal(0.05))]),
        clf_rhs=float(rng.normal(-1.0, 2.0)),
        safety_g=rng.normal(scale=0.1, size=(1, 2)), safety_rhs=float(rng.uniform(0, 0.05)),
        speed_limit=U_MAX, energy_centre=centre[None, :],
        energy_radius_sq=np.array([radius ** 2]),
        geofence=rng.uniform(0.05, 1.0, size=(1, 4)),
        collision_d=d, collision_rhs=np.where(used, rng.uniform(0, 0.3, ROWS), np.inf),
        max_flow=np.array([0.2]))


def cost(data, u, f):
    s = max(0.0, float(data.clf_a[0] @ u + data.clf_b[0] * f - data.clf_rhs))
    return float(u @ u) + SETTINGS.flow_weight * f * f + SETTINGS.clf_slack_weight * s


def exact_socp(data):
    """The same program with the exact discs, z = (u_x, u_y, f, s), in Clarabel's form."""
    rows, rhs = [], []

    def leq(coef, bound):
        rows.append(coef)
        rhs.append(bound)

    a, b = data.clf_a[0], data.clf_b[0]
    leq([a[0], a[1], b, -1.0], data.clf_rhs)
    g = -2.0 * data.safety_g[0]
    leq([g[0], g[1], 0, 0], data.safety_rhs)
    for coef, bound in zip(([-1, 0], [1, 0], [0, -1], [0, 1]), data.geofence[0]):
        leq([coef[0], coef[1], 0, 0], bound)
    for d, r in zip(data.collision_d, data.collision_rhs):
        if math.isfinite(r):
            leq([-d[0], -d[1], 0, 0], r)
    leq([0, 0, 1, 0], data.max_flow[0])
    leq([0, 0, -1, 0], 0.0)
    leq([0, 0, 0, -1], 0.0)
    centre, radius = data.energy_centre[0], math.sqrt(data.energy_radius_sq[0])
    cone_rows = [[0, 0, 0, 0], [-1, 0, 0, 0], [0, -1, 0, 0]] * 2
    cone_rhs = [U_MAX, 0.0, 0.0, radius, -centre[0], -centre[1]]
    a_mat = sp.csc_matrix(np.array(rows + cone_rows, dtype=float))
    b_vec = np.array(rhs + cone_rhs, dtype=float)
    p_mat = sp.csc_matrix(np.diag([2.0, 2.0, 2.0 * SETTINGS.flow_weight, 0.0]))
    q_vec = np.array([0, 0, 0, SETTINGS.clf_slack_weight], dtype=float)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    cones = [clarabel.NonnegativeConeT(len(rows)), clarabel.SecondOrderConeT(3),
             clarabel.SecondOrderConeT(3)]
    solution = clarabel.DefaultSolver(p_mat, q_vec, a_mat, b_vec, cones, settings).solve()
    assert str(solution.status) == 'Solved'
    x = np.array(solution.x)
    return x[:2], float(x[2])


def test_clarabel_backend_reaches_the_exact_optimum():
    rng = np.random.default_rng(11)
    qp = TeamQP(1, [(0, None)] * ROWS, EXACT)
    for _ in range(200):
        data = random_instance(rng)
        sol = qp.solve(data)
        assert sol.stage == 'none' and sol.status in ('clarabel: Solved', 'nominal: feasible')
        u_star, f_star = exact_socp(data)
        u, f = sol.velocity[0], float(sol.flow[0])
        assert cost(data, u, f) == pytest.approx(cost(data, u_star, f_star), rel=2e-3,
                                                  abs=2e-3)
        assert np.hypot(*u) <= U_MAX + 1e-7


def test_polygon_qp_meets_the_exact_discs_and_is_near_the_socp_optimum():
    rng = np.random.default_rng(7)
    qp = TeamQP(1, [(0, None)] * ROWS, SETTINGS)
    gaps, compared = [], 0
    for _ in range(300):
        data = random_instance(rng)
        sol = qp.solve(data)
        if sol.stage != 'none' or sol.status.split(':')[0] not in ('osqp', 'nominal'):
            continue            # relaxed, or left to the safety net: not a polygon answer
        u, f = sol.velocity[0], float(sol.flow[0])
        # The exact discs hold (the polygons are inside them).
        assert np.hypot(*u) <= U_MAX + 1e-6
        centre = data.energy_centre[0]
        assert np.hypot(*(u - centre)) <= math.sqrt(data.energy_radius_sq[0]) + 1e-6
        u_star, f_star = exact_socp(data)
        exact, ours = cost(data, u_star, f_star), cost(data, u, f)
        # An inner approximation costs at least the optimum, up to OSQP's tolerance (1e-4).
        assert ours >= exact - 1e-3 * (1 + abs(exact))
        assert ours <= exact + 0.10 * abs(exact) + 1e-3
        gaps.append((ours - exact) / (abs(exact) + 1e-3))
        compared += 1
    assert compared >= 280
    assert np.median(gaps) < 0.005 and np.percentile(gaps, 90) < 0.01


@pytest.mark.parametrize('settings', [SETTINGS, EXACT], ids=['osqp', 'clarabel'])
def test_a_feasible_nominal_point_is_the_answer_without_a_solver_call(settings):
    """Where u = 0, f = 0 meets every row, it is the optimum (cost 0) and no solver runs;
    where it misses any row by a hair, the solver answers."""
    rng = np.random.default_rng(5)
    qp = TeamQP(1, [(0, None)] * ROWS, settings)
    nominal = solved = 0
    for _ in range(200):
        data = random_instance(rng)
        sol = qp.solve(data)
        if sol.status != 'nominal: feasible':
            solved += 1
            continue
        nominal += 1
        assert sol.iterations == 0
        assert np.array_equal(sol.velocity, np.zeros((1, 2))) and sol.flow[0] == 0.0
        u_star, f_star = exact_socp(data)
        assert cost(data, u_star, f_star) == pytest.approx(0.0, abs=1e-6)
    assert nominal >= 20 and solved >= 20
    base = dataclasses.replace(random_instance(rng), clf_rhs=1.0, safety_rhs=0.01,
                               collision_rhs=np.full(ROWS, np.inf),
                               geofence=np.full((1, 4), 0.3))
    assert qp.solve(base).status == 'nominal: feasible'
    # The preferred velocity of a drone flying home passes unchanged when it is allowed.
    home = dataclasses.replace(base, preferred=np.array([[0.1, -0.05]]),
                               energy_centre=np.array([[0.1, -0.05]]))
    sol = qp.solve(home)
    assert sol.status == 'nominal: feasible'
    assert np.array_equal(sol.velocity, home.preferred)
    hair = -1e-6
    for broken in (dataclasses.replace(base, clf_rhs=hair),
                   dataclasses.replace(base, geofence=np.array([[0.3, 0.3, hair, 0.3]])),
                   dataclasses.replace(base, collision_rhs=np.array([np.inf, hair, np.inf,
                                                                     np.inf])),
                   dataclasses.replace(home, speed_limit=0.1),
                   dataclasses.replace(home, energy_centre=np.zeros((1, 2)),
                                       energy_radius_sq=np.array([0.1 ** 2]))):
        sol = qp.solve(broken)
        assert sol.status.split(':')[0] in ('osqp', 'clarabel')
        assert sol.iterations > 0


@pytest.mark.parametrize('settings', [SETTINGS, EXACT], ids=['osqp', 'clarabel'])
def test_infeasible_programs_relax_energy_first_then_safety(settings):
    qp = TeamQP(1, [(0, None)] * ROWS, settings)
    base = dict(clf_a=np.zeros((1, 2)), clf_b=np.zeros(1), clf_rhs=math.inf,
                safety_g=np.array([[0.1, 0.0]]), safety_rhs=0.0, speed_limit=U_MAX,
                geofence=np.ones((1, 4)), collision_d=np.zeros((ROWS, 2)),
                collision_rhs=np.full(ROWS, np.inf), max_flow=np.array([0.2]))
    # The energy disc lies beyond the speed limit: only the energy row can give way.
    far = QPData(energy_centre=np.array([[2.0, 0.0]]), energy_radius_sq=np.array([0.25]),
                 **base)
    sol = qp.solve(far)
    assert sol.stage == 'energy' and sol.energy_relaxation[0] > 0.5
    assert sol.safety_relaxation == 0.0 and np.hypot(*sol.velocity[0]) <= U_MAX + 1e-6
    # Safety wants u_x ≥ 0.3 (−0.2 u_x ≤ −0.06) and a collision row wants u_x ≤ −0.3: only
    # the last stage, where both may give way, is feasible.
    conflict = dict(base, safety_rhs=-0.06, collision_d=np.array([[-1.0, 0.0]] + [[0, 0]] * 3),
                    collision_rhs=np.array([-0.3] + [np.inf] * 3))
    sol = qp.solve(QPData(energy_centre=np.zeros((1, 2)), energy_radius_sq=np.array([1.0]),
                          **conflict))
    assert sol.stage == 'safety'
    assert sol.safety_relaxation + sol.collision_relaxation == pytest.approx(0.6, abs=2e-3)


@pytest.mark.parametrize('settings', [SETTINGS, EXACT], ids=['osqp', 'clarabel'])
def test_a_barrier_demanding_more_than_full_speed_goes_full_speed_and_says_so(settings):
    qp = TeamQP(1, [(0, None)] * ROWS, settings)
    # Safety demands u_x ≥ 1 m/s (row −0.2 u_x ≤ −0.2): beyond the speed limit.
    data = QPData(clf_a=np.zeros((1, 2)), clf_b=np.zeros(1), clf_rhs=math.inf,
                  safety_g=np.array([[0.1, 0.0]]), safety_rhs=-0.2, speed_limit=U_MAX,
                  energy_centre=np.zeros((1, 2)), energy_radius_sq=np.array([1.0]),
                  geofence=np.ones((1, 4)), collision_d=np.zeros((ROWS, 2)),
                  collision_rhs=np.full(ROWS, np.inf), max_flow=np.array([0.2]))
    sol = qp.solve(data)
    assert 'safety' in sol.clamped
    # Full speed along the gradient: the 16-gon's inner radius, u_max cos(π/16).
    assert sol.velocity[0] == pytest.approx([U_MAX * math.cos(math.pi / 16), 0.0], abs=1e-3)
