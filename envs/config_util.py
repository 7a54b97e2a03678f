"""Shared helpers for frozen-dataclass configs: JSON round trips and people-first validation.

Every component in the project keeps its defaults in one frozen dataclass. This module is
the one place that turns such a dataclass into JSON and back, and that raises the errors a
person sees when a field is wrong. It must never import jax: configs are checked before any
compile.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from typing import Any, Iterable, Mapping, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A config field holds a value that is not allowed. The message names field, value and rule."""


def fail(field: str, value: Any, allowed: str) -> None:
    raise ConfigError(f"config field '{field}' = {value!r} is not allowed: {allowed}")


def check_choice(field: str, value: Any, choices: Iterable[Any]) -> None:
    choices = tuple(choices)
    if value not in choices:
        fail(field, value, "allowed values are " + ", ".join(repr(c) for c in choices))


def check_range(field: str, value: float, low: float | None = None, high: float | None = None,
                low_inclusive: bool = True, high_inclusive: bool = True) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        fail(field, value, "must be a finite number")
    if low is not None and (value < low or (value == low and not low_inclusive)):
        fail(field, value, f"must be {'>=' if low_inclusive else '>'} {low}"
             + (f" and {'<=' if high_inclusive else '<'} {high}" if high is not None else ""))
    if high is not None and (value > high or (value == high and not high_inclusive)):
        fail(field, value, f"must be {'<=' if high_inclusive else '<'} {high}"
             + (f" and {'>=' if low_inclusive else '>'} {low}" if low is not None else ""))


def check_positive_int(field: str, value: Any, minimum: int = 1) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        fail(field, value, f"must be an integer >= {minimum}")


def parse_value(text: str) -> Any:
    """A command line's `FIELD=VALUE` value: JSON where it parses (0.3, true, [1, 2]), else the
    plain string (kalman). Every `--set`-style flag reads its values through this one function."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def to_dict(config: Any) -> dict:
    """A plain, JSON-ready dict of a (possibly nested) config dataclass."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def non_default(config: Any) -> dict:
    """to_dict(config) without the leaves (at any depth) that equal the config class's defaults.

    What a resume check or a stage hash should compare: a field added to a config later, at its
    default, then changes nothing (a run or stage written before the field existed still
    matches), while any field set away from its default still counts.
    """
    def strip(values: dict, defaults: dict) -> dict:
        out = {}
        for key, value in values.items():
            default = defaults.get(key, _MISSING)
            if isinstance(value, dict) and isinstance(default, dict):
                inner = strip(value, default)
                if inner:
                    out[key] = inner
            elif value != default:
                out[key] = value
        return out
    return strip(to_dict(config), to_dict(type(config)()))


_MISSING = object()


def to_json(config: Any, indent: int = 2) -> str:
    return json.dumps(dataclasses.asdict(config), indent=indent, sort_keys=True)


def _union_members(hint) -> tuple:
    """(hint,) for a plain type; the members of an Optional/Union hint."""
    return typing.get_args(hint) if typing.get_origin(hint) in (typing.Union, types.UnionType) else (hint,)


def from_dict(cls: type[T], data: Mapping[str, Any], path: str = "") -> T:
    """Builds `cls` from a dict, recursing into nested dataclasses; unknown keys are errors."""
    if not isinstance(data, Mapping):
        fail(path or cls.__name__, data, f"expected a mapping for {cls.__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        fail(f"{path + '.' if path else ''}{unknown[0]}", data[unknown[0]],
             f"unknown field of {cls.__name__}; known fields are " + ", ".join(sorted(fields)))
    kwargs = {}
    # A config written before its class had a preset field names the preset's numbers itself:
    # it was made under the one setting there was (e.g. SceneConfig's "legacy-10-iterations").
    preset = getattr(cls, "_preset_field", None)
    legacy = getattr(cls, "_preset_before_presets", None)
    if preset and legacy and preset not in data and set(cls._preset_fields) & set(data):
        kwargs[preset] = legacy
    # A config that a run wrote (it holds cls._written_marker, a field every written config of
    # the class has) before a field existed ran under that field's value of the time, which may
    # not be today's default (SceneConfig.circle_geom: "cylinder"). A user's partial dict
    # without the marker takes today's defaults.
    added_later = getattr(cls, "_values_before_fields", {})
    if added_later and getattr(cls, "_written_marker", None) in data:
        kwargs.update({name: value for name, value in added_later.items() if name not in data})
    for name, value in data.items():
        hint = hints[name]
        sub_path = f"{path + '.' if path else ''}{name}"
        if dataclasses.is_dataclass(hint) and isinstance(value, Mapping):
            value = from_dict(hint, value, sub_path)
        elif isinstance(value, list) and any(typing.get_origin(h) is tuple for h in _union_members(hint)):
            value = tuple(value)   # JSON has no tuples; Optional[Tuple[...]] fields too
        kwargs[name] = value
    return cls(**kwargs)


def from_json(cls: type[T], text: str) -> T:
    return from_dict(cls, json.loads(text))


def replace(config: T, _path: str = "", **changes: Any) -> T:
    """dataclasses.replace that also accepts dotted keys for nested fields ('physics.friction').

    _path: the dotted prefix of `config` inside its parent, so an error names the whole key."""
    flat: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for key, value in changes.items():
        head, _, rest = key.partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            flat[head] = value
    names = {f.name for f in dataclasses.fields(config)}
    for key in list(flat) + list(nested):
        if key not in names:
            fail(_path + key, changes.get(key), f"unknown field of {type(config).__name__}; known fields are "
                 + ", ".join(sorted(names)))
    for head, sub in nested.items():
        flat[head] = replace(getattr(config, head), _path=f"{_path}{head}.", **sub)
    # JSON and YAML give lists where the config holds tuples.
    flat = {k: tuple(v) if isinstance(v, list) else v for k, v in flat.items()}
    # A config whose fields a preset resolves (SceneConfig.physics_preset) re-resolves them when
    # it moves to another named preset, unless this call sets them too: the old preset's numbers
    # don't carry over. Moving to "custom" keeps them, as the starting point to edit.
    preset = getattr(config, "_preset_field", None)
    if preset and flat.get(preset, "custom") != "custom":
        for name in config._preset_fields:
            flat.setdefault(name, None)
    return dataclasses.replace(config, **flat)
