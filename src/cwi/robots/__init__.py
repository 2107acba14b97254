"""Robots known to cwi, by name."""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from typing import TYPE_CHECKING

from cwi.robots.builtin import BUILTIN_DESCRIPTIONS

if TYPE_CHECKING:
  from cwi.robots.spec import RobotSpec

_FACTORIES: dict[str, Callable[[], RobotSpec]] = {}
_BUILTIN = tuple(BUILTIN_DESCRIPTIONS)


def _register_builtin() -> None:
  # The built-in robots' actuators and collisions are mjlab cfgs: imported when a spec is built.
  from cwi.robots.g1 import make_g1_spec
  from cwi.robots.oli import make_oli_spec

  _FACTORIES.setdefault("oli", make_oli_spec)
  _FACTORIES.setdefault("g1", make_g1_spec)


def robot_names() -> tuple[str, ...]:
  """The known robots' names (without building any: no mjlab import)."""
  return tuple(dict.fromkeys((*_BUILTIN, *_FACTORIES)))


def robot_description(name: str) -> str:
  """One line about robot `name`; a built-in one's without building its spec (no mjlab)."""
  return BUILTIN_DESCRIPTIONS.get(name.lower()) or get_robot(name).description


@cache
def get_robot(name: str) -> RobotSpec:
  """The RobotSpec registered under `name` ('oli', 'g1')."""
  _register_builtin()
  key = name.lower()
  if key not in _FACTORIES:
    raise KeyError(f"unknown robot '{name}'; known robots: {', '.join(_FACTORIES)}")
  return _FACTORIES[key]()


def __getattr__(name: str):
  if name == "RobotSpec":  # `from cwi.robots import RobotSpec`, without importing it eagerly.
    from cwi.robots.spec import RobotSpec

    return RobotSpec
  raise AttributeError(f"module 'cwi.robots' has no attribute {name!r}")


__all__ = ["RobotSpec", "get_robot", "robot_description", "robot_names"]
