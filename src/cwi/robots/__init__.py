"""Robots known to cwi, by name."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from functools import cache
from typing import TYPE_CHECKING

from cwi.robots.builtin import BUILTIN_DESCRIPTIONS

if TYPE_CHECKING:
  from cwi.robots.spec import RobotSpec

_FACTORIES: dict[str, Callable[[], RobotSpec]] = {}
_BUILTIN = tuple(BUILTIN_DESCRIPTIONS)
_BUILTIN_FACTORIES = {
  "oli": ("cwi.robots.oli", "make_oli_spec"),
  "g1": ("cwi.robots.g1", "make_g1_spec"),
}
"""Built-in robot -> (module, factory), imported when that robot is asked for: G1's module is
mjlab's asset zoo (importing mjlab takes seconds), Oli's needs no mjlab until an entity is built."""


def robot_names() -> tuple[str, ...]:
  """The known robots' names (without building any: no mjlab import)."""
  return tuple(dict.fromkeys((*_BUILTIN, *_FACTORIES)))


def robot_description(name: str) -> str:
  """One line about robot `name`; a built-in one's without building its spec (no mjlab)."""
  return BUILTIN_DESCRIPTIONS.get(name.lower()) or get_robot(name).description


@cache
def get_robot(name: str) -> RobotSpec:
  """The RobotSpec registered under `name` ('oli', 'g1')."""
  key = name.lower()
  if key not in _FACTORIES and key in _BUILTIN_FACTORIES:
    module, factory = _BUILTIN_FACTORIES[key]
    _FACTORIES[key] = getattr(importlib.import_module(module), factory)
  if key not in _FACTORIES:
    raise KeyError(f"unknown robot '{name}'; known robots: {', '.join(robot_names())}")
  return _FACTORIES[key]()


def __getattr__(name: str):
  if name == "RobotSpec":  # `from cwi.robots import RobotSpec`, without importing it eagerly.
    from cwi.robots.spec import RobotSpec

    return RobotSpec
  raise AttributeError(f"module 'cwi.robots' has no attribute {name!r}")


__all__ = ["RobotSpec", "get_robot", "robot_description", "robot_names"]
