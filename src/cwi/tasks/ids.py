"""The CWI task ids: `Cwi-Teacher-<Robot>`, `Cwi-Student-<Robot>` and `Cwi-Student-<Robot>-Joint`
for each robot with a task, and their parsing. Light (no mjlab, no torch): `cwi.runs` checks a
run's task with it before anything is built."""

from __future__ import annotations

from typing import Literal

Variant = Literal["teacher", "student", "student_joint"]
VARIANTS: tuple[Variant, ...] = ("teacher", "student", "student_joint")
ACTOR_GROUP: dict[str, str] = {
  "teacher": "teacher",
  "student": "student",
  "student_joint": "student_joint",
}
"""The observation group each variant's policy acts on."""

ROBOT_TASK_NAMES = {"oli": "Oli", "g1": "G1"}


def task_id(robot: str, variant: Variant) -> str:
  name = ROBOT_TASK_NAMES.get(robot, robot)
  return {
    "teacher": f"Cwi-Teacher-{name}",
    "student": f"Cwi-Student-{name}",
    "student_joint": f"Cwi-Student-{name}-Joint",
  }[variant]


def cwi_task_ids() -> list[str]:
  return [task_id(r, v) for r in ROBOT_TASK_NAMES for v in VARIANTS]


def as_variant(name: str) -> Variant:
  """`name` as a `Variant`; a ValueError lists the variants otherwise."""
  for variant in VARIANTS:
    if variant == name:
      return variant
  raise ValueError(f"unknown CWI variant '{name}'; expected one of {VARIANTS}")


def parse_task_id(task: str) -> tuple[str, Variant]:
  """(robot, variant) of a CWI task id; a ValueError lists the known ids otherwise."""
  for robot in ROBOT_TASK_NAMES:
    for variant in VARIANTS:
      if task_id(robot, variant) == task:
        return robot, variant
  raise ValueError(f"unknown CWI task '{task}'; known: {', '.join(cwi_task_ids())}")
