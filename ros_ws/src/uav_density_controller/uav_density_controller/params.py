"""Scenario sections of the controller: the programs' gains, the battery, the charger, sensing.

Symbols of the paper (and SPEC §2) and their names here:

=============  ==============================  ========
paper          here                            unit
=============  ==============================  ========
σ (Σ)          ``sigma_localization_m`` σ_l     m
T (FP diff.)   ``motion_diffusion_m2ps`` D_m    m²/s
u_max          ``max_speed_mps``                m/s
f_max          ``max_flow_ps``                  1/s
α_v            ``alpha_clf``                    1/s
γ              ``clf_slack_weight``             —
ζ              ``flow_weight``                  —
α_h            ``alpha_safety``                 1/s
ε              ``safety_epsilon``               1/m²
ε_i            ``safety_share`` (a drone's part of ε: ``coefficients.drone_epsilon``)
δ_A            ``safety_margin_m``              m  (not in the paper: the band around A that
                                                   the barrier also guards)
α_E            ``alpha_energy``                 1/s
α_c            ``alpha_collision``              1/s
d_c            ``collision_radius_m``           m
δ_c            ``collision_margin_m``           m  (not in the paper: drones at work keep
                                                   d_c + δ_c between their estimates)
κ, β           ``target_scale``, ``deploy_boost``   target ρ_d = κ·clip(..)·(1 + β 1_D)
c_1, c_2       ``motion_cost``, ``hover_cost``  1/(m²/s), 1/s  (battery fraction)
E_min          ``min_energy``                   1
E_land         ``landing_reserve`` (not in the paper: the descent onto the pad)   1
E_em           ``emergency_energy`` (not in the paper: the vehicle's battery failsafe)   1
v_r            ``return_speed_mps``             m/s
C              ``charger`` disc                 m
d              ``detection_radius_m``           m
τ              ``certainty_decay_s``            s
=============  ==============================  ========
"""

from __future__ import annotations

import dataclasses

from fire_env.params import (ParameterError, param, require_length, require_non_negative,
                             require_positive, require_range)
# The sensor's section lives with the sensor (the fire simulator scans for each drone).
from fire_env.sensing import SensingParams  # noqa: F401  (re-exported)


QP_SOLVERS = ('clarabel', 'osqp')
# How a decentralized drone's part ε_i of ε is set (``coefficients.drone_epsilon``).
SAFETY_SHARES = ('neighbourhood', 'team')


@dataclasses.dataclass(frozen=True)
class ControllerParams:
    """Scenario section ``controller``: the density model and the gains of the programs."""

    sigma_localization_m: float = param(0.15, 'm', 'σ_l: std of each drone density (localisation)')
    motion_diffusion_m2ps: float = param(0.001, 'm^2/s', 'D_m: Fokker–Planck motion diffusion')
    max_speed_mps: float = param(0.5, 'm/s', 'u_max: speed limit')
    max_flow_ps: float = param(0.05, '1/s', 'f_max: largest flow rate (tank fraction per s)')
    alpha_clf: float = param(10.0, '1/s', 'α_v: CLF decay rate')
    clf_slack_weight: float = param(100.0, '1', 'γ: cost of the CLF slack')
    flow_weight: float = param(20.0, '1', 'ζ: cost of f² against |u|²')
    target_scale: float = param(1.0, '1/m^2', 'κ: scale of the target density ρ_d')
    deploy_boost: float = param(2.0, '1', 'β: ρ_d is multiplied by (1 + β) inside D')
    alpha_safety: float = param(2.0, '1/s', 'α_h: spatial-safety CBF rate')
    safety_epsilon: float = param(0.01, '1/m^2', 'ε: density mass ∫_A ρ² tolerated in A')
    safety_share: str = param('neighbourhood', '', "a decentralized drone's part ε_i of ε: "
                              'neighbourhood (ε shared by the drone and its neighbours '
                              "within d: the paper's barrier on each neighbourhood) or team "
                              "(ε / N: the team's barrier); docs/controller.md")
    safety_margin_m: float = param(0.0, 'm', 'δ_A: the barrier guards A widened by this '
                                   'much, so that h_s ≥ 0 holds at the true position '
                                   'while the estimate is within δ_A of it')
    alpha_energy: float = param(0.5, '1/s', 'α_E: energy CBF rate')
    alpha_collision: float = param(1.0, '1/s', 'α_c: collision CBF rate')
    collision_radius_m: float = param(0.7, 'm', 'd_c: smallest allowed distance between drones')
    collision_margin_m: float = param(0.0, 'm', 'δ_c: two drones at work (working layer, '
                                      'neither flying home) keep d_c + δ_c between their '
                                      'position estimates, so that estimates that err by δ_c '
                                      "together still keep d_c (0: the paper's barrier)")
    transit_queue_m: float = param(0.1, 'm', 'two drones of the transit layer whose '
                                   'distances to C differ by more than this queue: the '
                                   'nearer flies on, the farther yields (0: off, both '
                                   'take half; decentralized; docs/controller.md)')
    geofence_margin_m: float = param(0.1, 'm', 'keep the measured position this far inside Ω')
    alpha_geofence: float = param(1.0, '1/s', 'rate of the domain-keeping barrier')
    polygon_sides: int = param(16, '', 'sides of the polygons inscribed in the speed and '
                                       'energy discs')
    window_sigmas: float = param(4.0, '1', 'integrals over cells within this many σ of a drone')
    max_neighbours: int = param(8, '', 'most collision rows per drone, its nearest neighbours '
                                '(decentralized)')
    qp_solver: str = param('clarabel', '', 'QP solver: clarabel (interior point) or osqp '
                                           '(ADMM); docs/controller.md compares them')
    energy_slack_weight: float = param(1.0e3, '1', 'cost of relaxing the energy CBF '
                                                  '(when it must give way)')
    safety_slack_weight: float = param(1.0e4, '1', 'cost of relaxing spatial safety and '
                                                  'collision (last to give way)')

    def __post_init__(self) -> None:
        s = 'controller.'
        for name in ('sigma_localization_m', 'max_speed_mps', 'max_flow_ps', 'alpha_clf',
                     'clf_slack_weight', 'flow_weight', 'target_scale', 'alpha_safety',
                     'safety_epsilon', 'alpha_energy', 'alpha_collision', 'alpha_geofence',
                     'window_sigmas', 'energy_slack_weight', 'safety_slack_weight'):
            require_positive(s + name, getattr(self, name))
        for name in ('motion_diffusion_m2ps', 'deploy_boost', 'collision_radius_m',
                     'collision_margin_m', 'geofence_margin_m', 'safety_margin_m',
                     'transit_queue_m'):
            require_non_negative(s + name, getattr(self, name))
        if self.polygon_sides < 4:
            raise ParameterError(f'{s}polygon_sides must be >= 4, got {self.polygon_sides}')
        if self.qp_solver not in QP_SOLVERS:
            raise ParameterError(f'{s}qp_solver must be one of {", ".join(QP_SOLVERS)}, got '
                                 f'{self.qp_solver!r}')
        if self.safety_share not in SAFETY_SHARES:
            raise ParameterError(f'{s}safety_share must be one of {", ".join(SAFETY_SHARES)}, '
                                 f'got {self.safety_share!r}')
        if self.max_neighbours < 0:
            raise ParameterError(f'{s}max_neighbours must be >= 0, got {self.max_neighbours}')
        if self.window_sigmas < 3.0:
            raise ParameterError(f'{s}window_sigmas must be >= 3 (the densities must be '
                                 f'negligible outside), got {self.window_sigmas}')

    @property
    def collision_barrier_m(self) -> float:
        """d_c + δ_c: what the barrier of two drones at work keeps between their estimates."""
        return self.collision_radius_m + self.collision_margin_m


@dataclasses.dataclass(frozen=True)
class EnergyParams:
    """Scenario section ``energy``: battery model Ė = −c_1|u|² − c_2 outside C, charging in C."""

    motion_cost: float = param(0.08, 's/m^2', 'c_1: battery per second per (m/s)² of speed')
    hover_cost: float = param(0.02, '1/s', 'c_2: battery per second of flight')
    min_energy: float = param(0.1, '1', 'E_min: battery that must be left on arrival at C')
    landing_reserve: float = param(0.0, '1', 'E_land: battery for the descent onto the pad, '
                                   'kept on top of E_min (0: the vehicle docks where it '
                                   'arrives, as in the paper)')
    dock_energy: float = param(0.8, '1', 'a drone in C below this docks and charges')
    full_energy: float = param(0.91, '1', 'E_full: a docked drone leaves at this level')
    initial_energy: float = param(0.65, '1', 'E_0: battery at the start')
    charge_rate_ps: float = param(0.5, '1/s', 'Ė inside C while docked')
    refill_rate_ps: float = param(0.5, '1/s', 'tank refill rate while docked in C')
    return_speed_mps: float = param(0.3, 'm/s', 'v_r: speed of the energy estimate P to reach C')
    return_margin: float = param(0.05, '1', 'a drone whose h_E falls to this commits to flying '
                                 'home (until it reaches C)')
    emergency_energy: float = param(0.05, '1', "E_em: the vehicle's battery failsafe: outside C "
                                    'at or below this it lands where it is and stays down '
                                    "(PX4's BAT_EMERGEN_THR with COM_LOW_BAT_ACT Land); 0: "
                                    'none, it comes down where its battery runs out')
    wait_when_cut_off: bool = param(True, '', 'a drone flying home whose planner finds no safe '
                                    'path to C from where it is lands there and waits, '
                                    'battery kept, until one opens that its battery can '
                                    'fly (h_E >= 0) or A comes near (false: '
                                    'it hovers on, as in the paper)')
    wait_clearance_m: float = param(0.0, 'm', 'a drone waits on the ground only where no cell '
                                    'of A is this near, and takes off when one comes this '
                                    'near: the front advancing while it arms and climbs '
                                    "(0: where the planner refuses its start; the MAVLink "
                                    'backends raise it to 0.5)')

    def __post_init__(self) -> None:
        s = 'energy.'
        # c_1 > 0 makes the energy constraint a disc in u (SPEC §2.5).
        require_positive(s + 'motion_cost', self.motion_cost)
        require_positive(s + 'hover_cost', self.hover_cost)
        for name in ('min_energy', 'dock_energy', 'full_energy', 'initial_energy'):
            require_range(s + name, getattr(self, name), 0.0, 1.0)
        require_range(s + 'landing_reserve', self.landing_reserve, 0.0, 1.0)
        if not self.min_energy + self.landing_reserve < self.dock_energy:
            raise ParameterError(
                f'{s}min_energy + {s}landing_reserve ({self.min_energy} + '
                f'{self.landing_reserve}) must be below {s}dock_energy ({self.dock_energy})')
        if not self.min_energy < self.dock_energy <= self.full_energy:
            raise ParameterError(
                f'{s}min_energy ({self.min_energy}) < {s}dock_energy ({self.dock_energy}) <= '
                f'{s}full_energy ({self.full_energy}) must hold')
        require_positive(s + 'charge_rate_ps', self.charge_rate_ps)
        require_non_negative(s + 'refill_rate_ps', self.refill_rate_ps)
        require_positive(s + 'return_speed_mps', self.return_speed_mps)
        require_range(s + 'return_margin', self.return_margin, 0.0, 1.0)
        require_non_negative(s + 'wait_clearance_m', self.wait_clearance_m)
        # The failsafe is the last line, under the barrier's E_min, never in its way.
        if not 0.0 <= self.emergency_energy < self.min_energy:
            raise ParameterError(
                f'{s}emergency_energy ({self.emergency_energy}) must lie in [0, '
                f'{s}min_energy = {self.min_energy})')

    @property
    def energy_per_metre(self) -> float:
        """e_m = (c_1 v_r² + c_2) / v_r: battery per metre flown home at the return speed."""
        v = self.return_speed_mps
        return (self.motion_cost * v * v + self.hover_cost) / v


@dataclasses.dataclass(frozen=True)
class ChargerParams:
    """Scenario section ``charger``: the charging region C, a disc."""

    center_m: tuple[float, ...] = param((-1.2, -1.2), 'm', 'centre of C (x, y)')
    radius_m: float = param(0.5, 'm', 'radius of C')

    def __post_init__(self) -> None:
        require_length('charger.center_m', self.center_m, 2)
        require_positive('charger.radius_m', self.radius_m)

    def contains(self, x: float, y: float) -> bool:
        cx, cy = self.center_m
        return (x - cx) ** 2 + (y - cy) ** 2 <= self.radius_m ** 2
