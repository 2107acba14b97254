"""Observation terms (beyond mjlab's library terms)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from cwi.env.commands import (
  LOCO_COMMAND,
  LocomotionCommand,
  command_term,
)
from cwi.env.mdp.quantities import base_height, robot_of, upper_reference

if TYPE_CHECKING:
  from mjlab.envs import ManagerBasedRlEnv


def base_height_obs(env: ManagerBasedRlEnv) -> torch.Tensor:
  return base_height(env, robot_of(env))[:, None]


def upper_reference_hands(env: ManagerBasedRlEnv) -> torch.Tensor:
  """(N, 18) the student's reference: the hand keypoint triples of the current M_u frame."""
  return upper_reference(env).hand_keypoints


def upper_reference_joints(env: ManagerBasedRlEnv) -> torch.Tensor:
  """(N, 17) the upper joint targets of the current M_u frame (student_joint only)."""
  return upper_reference(env).joint_pos


def amp_condition(env: ManagerBasedRlEnv) -> torch.Tensor:
  """(N, 1) 1 where the goal in force has zero velocity (the squat discriminator scores it)."""
  loco = command_term(env, LOCO_COMMAND, LocomotionCommand)
  return loco.zero_velocity.float()[:, None]
