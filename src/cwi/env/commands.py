"""Locomotion goal g_l = [v_x, v_y, yaw rate, base height] sampling (paper Sec. III)."""

from __future__ import annotations

import torch

from cwi.robots.spec import CommandRanges

GOAL_FIELDS = ("lin_vel_x", "lin_vel_y", "ang_vel_z", "base_height")


def sample_locomotion_goals(
  num: int,
  ranges: CommandRanges,
  zero_velocity_share: float,
  generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
  """(num, 4) goals uniform over the command box, and (num,) bool "velocity is zero" flags.

  A `zero_velocity_share` of the goals (drawn independently per goal) gets zero velocity: those
  environments stand or squat, tracking only the height, and are scored by the squat
  discriminator; the others by the walk discriminator.
  """
  if not 0.0 <= zero_velocity_share <= 1.0:
    raise ValueError(f"zero_velocity_share must be in [0, 1], got {zero_velocity_share}")
  box = torch.tensor([getattr(ranges, f) for f in GOAL_FIELDS], dtype=torch.float32)
  unit = torch.rand(num, len(GOAL_FIELDS), generator=generator)
  goals = box[:, 0] + unit * (box[:, 1] - box[:, 0])
  standing = torch.rand(num, generator=generator) < zero_velocity_share
  goals[standing, :3] = 0.0
  return goals, standing
