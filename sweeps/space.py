"""Search spaces for NetAIF sweeps: declared in YAML or JSON, checked before anything compiles.

A space file maps RunConfig fields (dotted keys, e.g. `network.threshold`) to one of

    {grid: [v1, v2, ...]}            every value, crossed with the other grids
    {choice: [v1, v2, ...]}          one value drawn per trial (random / Optuna)
    {uniform: [low, high]}           float drawn uniformly
    {loguniform: [low, high]}        float drawn log-uniformly (low > 0)
    {int: [low, high]}               integer drawn uniformly, both ends included

plus optional top-level `base:` (fixed overrides for every trial), `seeds:` (int, seeds
per configuration), `first_seed:` (int, default 0: the seeds are first_seed, first_seed + 1,
...; keep sweep seeds apart from the seeds a result is reported on), `cells:` (a list of
override mappings, e.g. `[{env.case: default}, {env.case: A, env.deviation: 0.75}]`: every
configuration runs every cell with every seed, and its objective pools all of them, so a
search ranks configurations on the whole grid at once) and `objective:` (sweeps.objective.Objective
fields: metric, iterations_weight, bytes_weight). A bare list is shorthand for `grid`. Errors name the file, the key and
the problem, and every trial's RunConfig is built (and so validated) before any compile.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
from typing import Any, Dict, List, Mapping, Tuple

import numpy as np

from envs.config_util import ConfigError
from netaif_jax.config import RunConfig

KINDS = ("grid", "choice", "uniform", "loguniform", "int")


class SpaceError(ConfigError):
    """A malformed search space. The message names the file, the key and the problem."""


@dataclasses.dataclass(frozen=True)
class Parameter:
    key: str
    kind: str
    values: Tuple[Any, ...]


@dataclasses.dataclass(frozen=True)
class Space:
    path: str
    parameters: Tuple[Parameter, ...]
    base: Mapping[str, Any]
    seeds: int
    objective: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    first_seed: int = 0
    cells: Tuple[Mapping[str, Any], ...] = ({},)   # every configuration runs every cell

    @property
    def seed_values(self) -> List[int]:
        """The seeds every configuration runs: first_seed, first_seed + 1, ..."""
        return list(range(self.first_seed, self.first_seed + self.seeds))

    @property
    def grid(self) -> Tuple[Parameter, ...]:
        return tuple(p for p in self.parameters if p.kind == "grid")

    @property
    def sampled(self) -> Tuple[Parameter, ...]:
        return tuple(p for p in self.parameters if p.kind != "grid")


def _fail(path: str, key: str, problem: str):
    raise SpaceError(f"{path}: key '{key}': {problem}")


def _known_keys(cls=RunConfig, prefix: str = "") -> Dict[str, Any]:
    """Every dotted field of RunConfig with its default value."""
    out = {}
    default = cls()
    for field in dataclasses.fields(cls):
        value = getattr(default, field.name)
        name = prefix + field.name
        if dataclasses.is_dataclass(value):
            out.update(_known_keys(type(value), name + "."))
        else:
            out[name] = value
    return out


def _check_type(path: str, key: str, value: Any, default: Any) -> None:
    numeric = (int, float)
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, numeric) and not isinstance(value, bool)
    elif isinstance(default, tuple):
        ok = isinstance(value, (list, tuple))
    else:
        ok = isinstance(value, type(default))
    if not ok:
        _fail(path, key, f"value {value!r} has the wrong type: expected {type(default).__name__} "
                         f"like the default {default!r}")


def parse(data: Mapping[str, Any], path: str = "<space>") -> Space:
    if not isinstance(data, Mapping):
        _fail(path, "<top>", "a space file must be a mapping of parameter keys")
    known = _known_keys()
    base = dict(data.get("base") or {})
    seeds = data.get("seeds", 1)
    if not isinstance(seeds, int) or isinstance(seeds, bool) or seeds < 1:
        _fail(path, "seeds", f"must be an integer >= 1, got {seeds!r}")
    first_seed = data.get("first_seed", 0)
    if not isinstance(first_seed, int) or isinstance(first_seed, bool) or first_seed < 0:
        _fail(path, "first_seed", f"must be an integer >= 0, got {first_seed!r}")
    for key, value in base.items():
        if key not in known:
            _fail(path, f"base.{key}", "unknown parameter; known: " + ", ".join(sorted(known)))
        _check_type(path, f"base.{key}", value, known[key])
    cells = data.get("cells", [{}])
    if not isinstance(cells, list) or not cells or not all(isinstance(c, Mapping) for c in cells):
        _fail(path, "cells", f"must be a non-empty list of override mappings, got {cells!r}")
    for k, cell in enumerate(cells):
        for key, value in cell.items():
            if key not in known:
                _fail(path, f"cells[{k}].{key}", "unknown parameter; known: " + ", ".join(sorted(known)))
            _check_type(path, f"cells[{k}].{key}", value, known[key])
    objective = dict(data.get("objective") or {})
    objective_fields = ("metric", "iterations_weight", "bytes_weight")
    for key in objective:
        if key not in objective_fields:
            _fail(path, f"objective.{key}", "unknown objective field; known: " + ", ".join(objective_fields))
    parameters = []
    for key, spec in data.items():
        if key in ("base", "seeds", "first_seed", "objective", "cells"):
            continue
        if key not in known:
            _fail(path, key, "unknown parameter; known: " + ", ".join(sorted(known)))
        if isinstance(spec, list):
            spec = {"grid": spec}
        if not isinstance(spec, Mapping) or len(spec) != 1:
            _fail(path, key, f"must be a list or one of {{{', '.join(KINDS)}: ...}}, got {spec!r}")
        kind, values = next(iter(spec.items()))
        if kind not in KINDS:
            _fail(path, key, f"unknown kind {kind!r}; allowed: {', '.join(KINDS)}")
        if not isinstance(values, list) or not values:
            _fail(path, key, f"empty or non-list {kind} values: {values!r}")
        if kind in ("uniform", "loguniform", "int"):
            if len(values) != 2:
                _fail(path, key, f"{kind} takes [low, high], got {values!r}")
            low, high = values
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
                _fail(path, key, f"{kind} bounds must be numbers, got {values!r}")
            empty = low > high if kind == "int" else low >= high
            if empty:
                _fail(path, key, f"empty range [{low}, {high}]")
            if kind == "loguniform" and low <= 0:
                _fail(path, key, f"loguniform needs low > 0, got {low}")
            if kind == "int" and not all(isinstance(v, int) for v in values):
                _fail(path, key, f"int bounds must be integers, got {values!r}")
            _check_type(path, key, int(low) if kind == "int" else float(low), known[key])
        else:
            for value in values:
                _check_type(path, key, value, known[key])
        parameters.append(Parameter(key, kind, tuple(values)))
    swept = {p.key for p in parameters} | set(base)
    for k, cell in enumerate(cells):
        clash = sorted(swept & set(cell))
        if clash:
            _fail(path, f"cells[{k}].{clash[0]}", "is also set by base or swept; a cell may only set keys nothing else sets")
    space = Space(path, tuple(parameters), base, seeds, objective, first_seed, tuple(dict(c) for c in cells))
    try:
        from sweeps.objective import Objective
        Objective(**objective)
    except ConfigError as error:
        _fail(path, "objective", str(error))
    return space


def load(path: str) -> Space:
    """Reads a .yaml/.yml/.json space file and parses it (no compile, no jax)."""
    if not os.path.exists(path):
        raise SpaceError(f"{path}: no such space file")
    with open(path) as f:
        text = f.read()
    try:
        if path.endswith((".yaml", ".yml")):
            import yaml
            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
    except Exception as error:  # a parse error is the file's problem, said with its name
        raise SpaceError(f"{path}: cannot parse: {error}") from None
    return parse(data, path)


def _sample(parameter: Parameter, rng: np.random.Generator):
    low_high = parameter.values
    if parameter.kind in ("choice", "grid"):
        return parameter.values[int(rng.integers(len(parameter.values)))]
    if parameter.kind == "uniform":
        return float(rng.uniform(*low_high))
    if parameter.kind == "loguniform":
        return float(math.exp(rng.uniform(math.log(low_high[0]), math.log(low_high[1]))))
    return int(rng.integers(low_high[0], low_high[1] + 1))


def grid_trials(space: Space) -> List[Dict[str, Any]]:
    """The cartesian product of grid parameters (sampled ones must not be present)."""
    if space.sampled:
        _fail(space.path, space.sampled[0].key, "the grid strategy needs grid values, not a distribution")
    keys = [p.key for p in space.grid]
    return [{**space.base, **dict(zip(keys, combo))}
            for combo in itertools.product(*(p.values for p in space.grid))]


def random_trials(space: Space, n: int, seed: int) -> List[Dict[str, Any]]:
    """`n` configurations, each parameter drawn independently (grids act as choices)."""
    rng = np.random.default_rng(seed)
    return [{**space.base, **{p.key: _sample(p, rng) for p in space.parameters}} for _ in range(n)]


def run_config(overrides: Mapping[str, Any], base: RunConfig | None = None) -> RunConfig:
    """The validated RunConfig of one trial's overrides."""
    return (base or RunConfig()).replace(**dict(overrides))


def trial_id(config: RunConfig, seed: int) -> str:
    """Stable id of a (configuration, seed): a hash of the resolved config without its seed."""
    payload = json.loads(config.replace(seed=0).to_json())
    text = json.dumps(payload, sort_keys=True) + f"|seed={seed}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]
