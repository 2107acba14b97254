"""Reward terms: raw values; kernels in `cwi.env.rewards`, weights and groups in the cfg."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from mjlab.managers.scene_entity_config import SceneEntityCfg

from cwi.env import rewards as cwi_rewards
from cwi.env.commands import (
  HEAD_COMMAND,
  LOCO_COMMAND,
  HeadCommand,
  command_tensor,
  command_term,
)
from cwi.env.mdp.quantities import (
  base_height,
  heading_frame_lin_vel_xy,
  id_list,
  robot_of,
  upper_keypoints_b,
  upper_reference,
)

if TYPE_CHECKING:
  from mjlab.envs import ManagerBasedRlEnv


def lin_vel_xy_term(
  env: ManagerBasedRlEnv, sigma: float = cwi_rewards.LIN_VEL_SIGMA_MPS
) -> torch.Tensor:
  goal = command_tensor(env, LOCO_COMMAND)
  v_xy = heading_frame_lin_vel_xy(robot_of(env))
  return cwi_rewards.lin_vel_xy_reward(v_xy, goal[:, :2], sigma)


def ang_vel_z_term(
  env: ManagerBasedRlEnv, sigma: float = cwi_rewards.ANG_VEL_SIGMA_RADPS
) -> torch.Tensor:
  goal = command_tensor(env, LOCO_COMMAND)
  yaw_rate = robot_of(env).data.root_link_ang_vel_w[:, 2]
  return cwi_rewards.ang_vel_z_reward(yaw_rate, goal[:, 2], sigma)


def base_height_term(
  env: ManagerBasedRlEnv, sigma: float = cwi_rewards.BASE_HEIGHT_SIGMA_M
) -> torch.Tensor:
  goal = command_tensor(env, LOCO_COMMAND)
  return cwi_rewards.base_height_reward(base_height(env, robot_of(env)), goal[:, 3], sigma)


def upper_dof_pos_term(
  env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg, sigma: float = cwi_rewards.UPPER_DOF_SIGMA_RAD
) -> torch.Tensor:
  q = robot_of(env).data.joint_pos[:, asset_cfg.joint_ids]
  return cwi_rewards.upper_dof_pos_reward(q, upper_reference(env).ref["joint_pos"], sigma)


def tri_keypoint_term(
  env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg, sigma: float = cwi_rewards.TRI_KEYPOINT_SIGMA_M
) -> torch.Tensor:
  term = upper_reference(env)
  points = upper_keypoints_b(
    robot_of(env), id_list(asset_cfg.body_ids, "body_ids"), term.reference.key_keypoint_offsets
  )
  return cwi_rewards.tri_keypoint_reward(points, term.ref["body_keypoints"], sigma)


def head_error_sq(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  """|q_head - q_head^cmd|^2 (the head tracking term is this with a negative weight)."""
  head = command_term(env, HEAD_COMMAND, HeadCommand)
  q = robot_of(env).data.joint_pos[:, asset_cfg.joint_ids]
  return torch.sum((q - head.command) ** 2, dim=-1)


def action_rate_l2_slice(env: ManagerBasedRlEnv, start: int, stop: int) -> torch.Tensor:
  """mjlab's `action_rate_l2` on action entries [start, stop) (one body part's joints), so each
  reward group is charged only for its own joints' jitter."""
  am = env.action_manager
  return torch.sum((am.action[:, start:stop] - am.prev_action[:, start:stop]) ** 2, dim=1)
