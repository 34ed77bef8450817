"""Scenarios: one YAML file in the ROS 2 parameter-file layout, read by every node and the
simulator.

Layout::

    /**:                      # or a node name: the file serves every node alike
      ros__parameters:
        run:     {...}        # RunParams
        grid:    {...}        # fire_env.grid.GridParams
        fire:    {...}        # fire_env.fire_model.FireParams
        regions: {...}        # fire_env.regions.RegionThresholds
        controller: {...}     # uav_density_controller.params.ControllerParams
        energy:  {...}        # uav_density_controller.params.EnergyParams
        charger: {...}        # uav_density_controller.params.ChargerParams
        sensing: {...}        # uav_density_controller.params.SensingParams
        planner: {...}        # charger_planner.planner.PlannerParams
        team:    {...}        # firefleet.team_start.TeamParams
        px4:     {...}        # px4_bridge.px4_params.Px4Params (--backend px4 only)

Nested keys are what ``--params-file`` turns into dotted ROS parameter names
(``fire.diffusivity_m2ps``). Loading validates everything once; every error names the
parameter. Shipped scenarios are looked up by name (``paper``) in this package's
``scenarios/`` folder.
"""

from __future__ import annotations

import dataclasses
from functools import cached_property
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from fire_env.fire_model import FireParams, WindField
from fire_env.grid import Grid, GridParams
from fire_env.params import (ParameterError, describe_section, section_from_mapping,
                             section_to_mapping)
from charger_planner.planner import PlannerParams
from fire_env.regions import RegionThresholds
from fire_env.run import RunParams
from firefleet.team_start import TeamParams
from px4_bridge.px4_params import Px4Params
from uav_density_controller.params import (ChargerParams, ControllerParams, EnergyParams,
                                           SensingParams)

SCENARIO_DIR = Path(__file__).parent / 'scenarios'
DEFAULT_SCENARIO = 'paper'
SECTIONS: dict[str, type] = {
    'run': RunParams,
    'grid': GridParams,
    'fire': FireParams,
    'regions': RegionThresholds,
    'controller': ControllerParams,
    'energy': EnergyParams,
    'charger': ChargerParams,
    'sensing': SensingParams,
    'planner': PlannerParams,
    'team': TeamParams,
    'px4': Px4Params,
}


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A fully resolved, validated scenario."""

    run: RunParams
    grid_params: GridParams
    fire: FireParams
    regions: RegionThresholds
    controller: ControllerParams = ControllerParams()
    energy: EnergyParams = EnergyParams()
    charger: ChargerParams = ChargerParams()
    sensing: SensingParams = SensingParams()
    planner: PlannerParams = PlannerParams()
    team: TeamParams = TeamParams()
    px4: Px4Params = Px4Params()
    source: str = ''          # file it came from ('' when built in code)

    def __post_init__(self) -> None:
        self.fire.check_within(self.grid)
        self.regions.check_above_ambient(self.fire.ambient_temperature_K)
        if self.planner.goal_margin_m >= self.charger.radius_m:
            raise ParameterError(f'planner.goal_margin_m ({self.planner.goal_margin_m}) must be '
                                 f'below charger.radius_m ({self.charger.radius_m})')
        if not self.grid.contains(*self.charger.center_m):
            raise ParameterError(f'charger.center_m {self.charger.center_m} is outside the '
                                 f'domain {self.grid.bounds}')
        if self.fire.wind_field_file:
            self.wind()   # load and check the file now, not mid-run

    @cached_property
    def grid(self) -> Grid:
        """The domain's grid, built once (a Scenario, like its Grid, never changes; the
        batch simulator asks for it several times a step)."""
        return self.grid_params.grid()

    def wind(self) -> WindField:
        """The wind field: uniform ``fire.wind_mps`` or the per-cell ``fire.wind_field_file``."""
        if not self.fire.wind_field_file:
            return WindField.uniform(*self.fire.wind_mps)
        path = Path(self.fire.wind_field_file)
        if not path.is_absolute() and self.source:
            path = Path(self.source).parent / path
        try:
            array = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise ParameterError(f'fire.wind_field_file: cannot read {path}: {exc}') from exc
        return WindField.from_array(array, self.grid, 'fire.wind_field_file')

    def sections(self) -> dict[str, Any]:
        return {'run': self.run, 'grid': self.grid_params, 'fire': self.fire,
                'regions': self.regions, 'controller': self.controller, 'energy': self.energy,
                'charger': self.charger, 'sensing': self.sensing, 'planner': self.planner,
                'team': self.team, 'px4': self.px4}

    def to_document(self) -> dict[str, Any]:
        """The scenario as a YAML document in the ros__parameters layout (round-trips)."""
        params = {name: section_to_mapping(sec) for name, sec in self.sections().items()}
        return {'/**': {'ros__parameters': params}}

    def describe(self) -> list[dict[str, Any]]:
        """Every parameter as a row: dotted name, value, unit, description."""
        rows = []
        for name, sec in self.sections().items():
            rows.extend(describe_section(sec, name))
        return rows


def scenario_from_parameters(params: Mapping[str, Any], source: str = '') -> Scenario:
    """Build a scenario from the ``ros__parameters`` mapping."""
    if not isinstance(params, Mapping):
        raise ParameterError(f'ros__parameters must be a mapping, got {type(params).__name__}')
    unknown = sorted(set(params) - set(SECTIONS))
    if unknown:
        raise ParameterError(
            f'{unknown[0]} is not a known scenario section; known: {", ".join(SECTIONS)}')
    built = {name: section_from_mapping(cls, name, params.get(name))
             for name, cls in SECTIONS.items()}
    return Scenario(run=built['run'], grid_params=built['grid'], fire=built['fire'],
                    regions=built['regions'], controller=built['controller'],
                    energy=built['energy'], charger=built['charger'],
                    sensing=built['sensing'], planner=built['planner'], team=built['team'],
                    px4=built['px4'], source=source)


def scenario_from_document(document: Any, source: str = '') -> Scenario:
    """Build a scenario from a parsed YAML document in the ROS 2 parameter-file layout."""
    where = source or 'scenario'
    if not isinstance(document, Mapping) or len(document) != 1:
        raise ParameterError(
            f'{where}: expected one top-level key (/** or a node name) holding ros__parameters')
    (node, body), = document.items()
    if not isinstance(body, Mapping) or set(body) != {'ros__parameters'}:
        raise ParameterError(f'{where}: {node} must hold exactly one key, ros__parameters')
    return scenario_from_parameters(body['ros__parameters'], source)


def resolve_scenario_path(name_or_path: str) -> Path:
    """A shipped scenario's file by name, or the given path."""
    path = Path(name_or_path)
    if path.suffix in ('.yaml', '.yml') or path.exists():
        return path
    shipped = SCENARIO_DIR / f'{name_or_path}.yaml'
    if shipped.exists():
        return shipped
    names = ', '.join(sorted(p.stem for p in SCENARIO_DIR.glob('*.yaml')))
    raise ParameterError(f'scenario {name_or_path!r} is neither a file nor a shipped scenario '
                         f'({names})')


def apply_overrides(params: Mapping[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """A copy of ``params`` with ``SECTION.KEY=VALUE`` overrides (VALUE read as YAML)."""
    merged = {name: dict(sec) if isinstance(sec, Mapping) else sec
              for name, sec in params.items()}
    for text in overrides:
        dotted, sep, raw = text.partition('=')
        section, dot, key = dotted.strip().partition('.')
        if not (sep and dot and section and key):
            raise ParameterError(f'an override must look like SECTION.KEY=VALUE, got {text!r}')
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as exc:
            raise ParameterError(f'{dotted}: cannot read value {raw!r}: {exc}') from exc
        current = merged.setdefault(section, {})
        if not isinstance(current, dict):
            raise ParameterError(f'{section} must be a mapping of parameters, got {current!r}')
        current[key] = value
    return merged


def load_scenario(name_or_path: str = DEFAULT_SCENARIO,
                  overrides: Sequence[str] = ()) -> Scenario:
    """Load and validate a scenario by shipped name or file path.

    ``overrides`` are ``SECTION.KEY=VALUE`` strings applied on top of the file, validated like
    the file itself (e.g. ``grid.cell_m=0.05``).
    """
    path = resolve_scenario_path(name_or_path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParameterError(f'cannot read scenario file {path}: {exc}') from exc
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError(f'{path} is not valid YAML: {exc}') from exc
    if overrides:
        scenario_from_document(document, str(path))   # report the file's own errors first
        (node, body), = document.items()
        document = {node: {'ros__parameters': apply_overrides(body['ros__parameters'],
                                                              overrides)}}
    return scenario_from_document(document, str(path))


def dump_scenario(scenario: Scenario) -> str:
    """YAML text of a scenario (every parameter, in the ros__parameters layout)."""
    return yaml.safe_dump(scenario.to_document(), sort_keys=False)
