"""Robots known to cwi, by name."""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

from cwi.robots.spec import RobotSpec

_FACTORIES: dict[str, Callable[[], RobotSpec]] = {}


def _register_builtin() -> None:
  from cwi.robots.g1 import make_g1_spec
  from cwi.robots.oli import make_oli_spec

  _FACTORIES.setdefault("oli", make_oli_spec)
  _FACTORIES.setdefault("g1", make_g1_spec)


def robot_names() -> tuple[str, ...]:
  _register_builtin()
  return tuple(_FACTORIES)


@cache
def get_robot(name: str) -> RobotSpec:
  """The RobotSpec registered under `name` ('oli', 'g1')."""
  _register_builtin()
  key = name.lower()
  if key not in _FACTORIES:
    raise KeyError(f"unknown robot '{name}'; known robots: {', '.join(_FACTORIES)}")
  return _FACTORIES[key]()


__all__ = ["RobotSpec", "get_robot", "robot_names"]
