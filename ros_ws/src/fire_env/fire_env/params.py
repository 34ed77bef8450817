"""Validated parameter sections: frozen dataclasses built from scenario mappings.

Every package describes its part of the scenario YAML as one frozen dataclass per section
(``grid``, ``fire``, ...). Each field carries its unit and a one-line description in its
metadata, so the resolved scenario can be printed with units, and each section validates
itself in ``__post_init__`` with errors that name the parameter (``fire.diffusivity_m2ps``).

The helpers here do the generic part once: type coercion from YAML values, refusal of
unknown keys and non-numbers, and the small ``require_*`` checks.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any, Mapping


class ParameterError(ValueError):
    """A scenario parameter is missing, unknown, mistyped or out of range.

    The message always starts with the parameter's full dotted name.
    """


def param(default: Any, unit: str, doc: str) -> Any:
    """A dataclass field with its unit and description attached as metadata."""
    if isinstance(default, list):
        default = tuple(default)
    return dataclasses.field(default=default, metadata={'unit': unit, 'doc': doc})


def require_finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ParameterError(f'{name} must be finite, got {value!r}')


def require_positive(name: str, value: float) -> None:
    require_finite(name, value)
    if value <= 0:
        raise ParameterError(f'{name} must be > 0, got {value!r}')


def require_non_negative(name: str, value: float) -> None:
    require_finite(name, value)
    if value < 0:
        raise ParameterError(f'{name} must be >= 0, got {value!r}')


def require_range(name: str, value: float, low: float, high: float) -> None:
    require_finite(name, value)
    if not low <= value <= high:
        raise ParameterError(f'{name} must be in [{low}, {high}], got {value!r}')


def require_length(name: str, values: tuple, length: int) -> None:
    if len(values) != length:
        raise ParameterError(f'{name} must have {length} entries, got {len(values)}')


def _coerce(name: str, value: Any, kind: Any) -> Any:
    """Convert one YAML value to the field's declared type, or refuse it by name."""
    origin = typing.get_origin(kind)
    if origin is tuple:
        (item_kind, _ellipsis) = typing.get_args(kind)
        if not isinstance(value, (list, tuple)):
            raise ParameterError(f'{name} must be a list, got {value!r}')
        return tuple(_coerce(f'{name}[{k}]', v, item_kind) for k, v in enumerate(value))
    if kind is float:
        # bool is an int in Python; a YAML 'true' is never meant as a number.
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f'{name} must be a number, got {value!r}')
        value = float(value)
        require_finite(name, value)
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f'{name} must be an integer, got {value!r}')
        return value
    if kind is bool:
        if not isinstance(value, bool):
            raise ParameterError(f'{name} must be true or false, got {value!r}')
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ParameterError(f'{name} must be a string, got {value!r}')
        return value
    raise TypeError(f'unsupported parameter type {kind!r} for {name}')


def section_from_mapping(cls: type, section: str, mapping: Mapping[str, Any] | None) -> Any:
    """Build the dataclass ``cls`` for scenario section ``section`` from a YAML mapping.

    Missing keys take their defaults; unknown keys, wrong types and non-finite numbers are
    refused with a :class:`ParameterError` naming ``section.key``.
    """
    mapping = {} if mapping is None else mapping
    if not isinstance(mapping, Mapping):
        raise ParameterError(f'{section} must be a mapping of parameters, got {mapping!r}')
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(mapping) - set(fields))
    if unknown:
        raise ParameterError(
            f'{section}.{unknown[0]} is not a known parameter; '
            f'known in {section}: {", ".join(sorted(fields))}')
    kwargs = {key: _coerce(f'{section}.{key}', value, hints[key])
              for key, value in mapping.items()}
    return cls(**kwargs)


def section_to_mapping(instance: Any) -> dict[str, Any]:
    """The YAML mapping of a section: every field, tuples as lists (round-trips)."""
    out = {}
    for f in dataclasses.fields(instance):
        if not f.init:
            continue
        value = getattr(instance, f.name)
        out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


def describe_section(instance: Any, section: str) -> list[dict[str, Any]]:
    """Rows (name, value, unit, doc) describing every parameter of a section."""
    rows = []
    for f in dataclasses.fields(instance):
        if not f.init:
            continue
        value = getattr(instance, f.name)
        rows.append({
            'name': f'{section}.{f.name}',
            'value': list(value) if isinstance(value, tuple) else value,
            'unit': f.metadata.get('unit', ''),
            'doc': f.metadata.get('doc', ''),
        })
    return rows
