"""Environments of netaif-jax, by name. Nothing in here knows about NetAIF.

    env = envs.make("valve", shape="mixed", case="A", deviation=0.75)
"""

from __future__ import annotations

from typing import Callable, Dict

_REGISTRY: Dict[str, Callable] = {}


def register(name: str, constructor: Callable) -> None:
    if name in _REGISTRY:
        raise ValueError(f"environment {name!r} is already registered")
    _REGISTRY[name] = constructor


def registered() -> tuple:
    return tuple(sorted(_REGISTRY))


def make(name: str, config=None, **overrides):
    """Builds a registered environment from its config (or defaults) plus keyword overrides."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown environment {name!r}; registered: {', '.join(registered())}")
    return _REGISTRY[name](config, **overrides)


def _valve(config=None, **overrides):
    from envs.valve.env import ValveEnv
    return ValveEnv(config, **overrides)


register("valve", _valve)
