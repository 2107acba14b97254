"""Metric terms (per step; mjlab averages them over the episode as Episode_Metrics/<name>)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from mjlab.managers.scene_entity_config import SceneEntityCfg

from cwi.env.commands import (
  LOCO_COMMAND,
  command_tensor,
)
from cwi.env.mdp.quantities import (
  base_height,
  hand_keypoints_b,
  heading_frame_lin_vel_xy,
  id_list,
  kabsch_rotation,
  links_b,
  robot_of,
  rotation_angle,
  upper_reference,
)
from cwi.env.mdp.rewards import head_error_sq

if TYPE_CHECKING:
  from mjlab.envs import ManagerBasedRlEnv


def upper_rotation_error(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  """(N,) mean angle (rad) between the K_u link orientations and the reference's (base frame)."""
  _, rot = links_b(robot_of(env), id_list(asset_cfg.body_ids, "body_ids"))
  ref = upper_reference(env).ref["body_rot"]
  return rotation_angle(ref.transpose(-1, -2) @ rot).mean(dim=-1)


def _hand_points(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  offsets = upper_reference(env).reference.hand_keypoint_offsets
  return hand_keypoints_b(robot_of(env), id_list(asset_cfg.site_ids, "site_ids"), offsets)


def hand_position_error(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  """(N,) mean distance (m) of the two hands' keypoints to the reference's."""
  ref = upper_reference(env).ref["hand_keypoints"]
  return (_hand_points(env, asset_cfg) - ref).norm(dim=-1).mean(dim=(-1, -2))


def hand_rotation_error(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  """(N,) mean angle (rad) between each hand's orientation and the reference's, from their
  keypoint triples (the reference stores keypoints, not frames)."""
  ref = upper_reference(env).ref["hand_keypoints"]
  return rotation_angle(kabsch_rotation(_hand_points(env, asset_cfg), ref)).mean(dim=-1)


def lin_vel_error(env: ManagerBasedRlEnv) -> torch.Tensor:
  goal = command_tensor(env, LOCO_COMMAND)
  return (heading_frame_lin_vel_xy(robot_of(env)) - goal[:, :2]).norm(dim=-1)


def yaw_rate_error(env: ManagerBasedRlEnv) -> torch.Tensor:
  goal = command_tensor(env, LOCO_COMMAND)
  return (robot_of(env).data.root_link_ang_vel_w[:, 2] - goal[:, 2]).abs()


def height_error(env: ManagerBasedRlEnv) -> torch.Tensor:
  goal = command_tensor(env, LOCO_COMMAND)
  return (base_height(env, robot_of(env)) - goal[:, 3]).abs()


def head_error(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  """(N,) RMS neck joint error (rad)."""
  n = len(id_list(asset_cfg.joint_ids, "joint_ids"))
  return torch.sqrt(head_error_sq(env, asset_cfg) / n)
