"""The CWI env's terms as mjlab functions: robot-side quantities (in the frames the datasets use),
observations, rewards, terminations and metrics. Reward kernels and weights live in
`cwi.env.rewards`; the cfg that wires these up is `cwi.tasks.env_cfg`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from mjlab.envs import mdp as envs_mdp
from mjlab.managers.scene_entity_config import SceneEntityCfg
from mjlab.utils.lab_api.math import matrix_from_quat

from cwi.env import rewards as cwi_rewards
from cwi.env.commands import (
  HEAD_COMMAND,
  LOCO_COMMAND,
  UPPER_COMMAND,
  HeadCommand,
  LocomotionCommand,
  UpperReferenceCommand,
  command_tensor,
  command_term,
)

if TYPE_CHECKING:
  from mjlab.entity import Entity
  from mjlab.envs import ManagerBasedRlEnv


# Robot-side quantities.


def _robot(env: ManagerBasedRlEnv) -> Entity:
  return env.scene["robot"]


def _upper(env: ManagerBasedRlEnv) -> UpperReferenceCommand:
  return command_term(env, UPPER_COMMAND, UpperReferenceCommand)


def _ids(ids: list[int] | slice, what: str) -> list[int]:
  """A resolved SceneEntityCfg id field as a list: these terms index a few named links / joints,
  never all of them (mjlab resolves 'all, in order' to slice(None))."""
  if isinstance(ids, slice):
    raise TypeError(f"{what}: expected a list of ids, got {ids} (all of the robot's)")
  return ids


def heading_frame_lin_vel_xy(robot: Entity) -> torch.Tensor:
  """(N, 2) planar base velocity in the heading frame (as M_l and the goal are expressed)."""
  heading = robot.data.heading_w
  c, s = torch.cos(heading), torch.sin(heading)
  v = robot.data.root_link_lin_vel_w
  return torch.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]], dim=-1)


def base_height(env: ManagerBasedRlEnv, robot: Entity) -> torch.Tensor:
  """(N,) base origin above the env origin (flat ground: above the ground)."""
  return robot.data.root_link_pos_w[:, 2] - env.scene.env_origins[:, 2]


def _in_base_frame(
  robot: Entity, pos_w: torch.Tensor, quat_w: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
  """World poses (N, K, 3) / (N, K, 4) as positions and orientations in the base frame."""
  base_rot_t = matrix_from_quat(robot.data.root_link_quat_w).transpose(-1, -2)
  rel = pos_w - robot.data.root_link_pos_w[:, None]
  pos = torch.einsum("nij,nkj->nki", base_rot_t, rel)
  return pos, base_rot_t[:, None] @ matrix_from_quat(quat_w)


def links_b(robot: Entity, body_ids: list[int]) -> tuple[torch.Tensor, torch.Tensor]:
  """(N, K, 3) positions and (N, K, 3, 3) orientations of bodies in the base frame (as M_u)."""
  data = robot.data
  return _in_base_frame(
    robot, data.body_link_pos_w[:, body_ids], data.body_link_quat_w[:, body_ids]
  )


def upper_keypoints_b(robot: Entity, body_ids: list[int], offsets: torch.Tensor) -> torch.Tensor:
  """(N, K, 3, 3) the three keypoints of each K_u link in the base frame, as M_u stores them."""
  pos, rot = links_b(robot, body_ids)
  return pos[:, :, None] + torch.einsum("nkij,kpj->nkpi", rot, offsets)


def hand_keypoints_b(robot: Entity, site_ids: list[int], offsets: torch.Tensor) -> torch.Tensor:
  """(N, 2, 3, 3) the keypoint triples of the two hand sites in the base frame, as M_u stores
  them; `offsets` (2, 3, 3) are the points in each site's frame."""
  base_rot_t = matrix_from_quat(robot.data.root_link_quat_w).transpose(-1, -2)
  site_rot = matrix_from_quat(robot.data.site_quat_w[:, site_ids])
  points_w = robot.data.site_pos_w[:, site_ids, None] + torch.einsum(
    "nhij,hpj->nhpi", site_rot, offsets
  )
  rel = points_w - robot.data.root_link_pos_w[:, None, None]
  return torch.einsum("nij,nhpj->nhpi", base_rot_t, rel)


def hand_frames_b(robot: Entity, site_ids: list[int]) -> tuple[torch.Tensor, torch.Tensor]:
  """(N, 2, 3) origins and (N, 2, 3, 3) orientations of the hand sites in the base frame."""
  data = robot.data
  return _in_base_frame(robot, data.site_pos_w[:, site_ids], data.site_quat_w[:, site_ids])


def hand_frames_from_keypoints(
  points: torch.Tensor, offsets: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
  """The hand frames (origin (..., 2, 3), orientation (..., 2, 3, 3)) a reference's keypoint
  triples (..., 2, 3, 3) encode, given the triples' offsets in the site frame (2, 3, 3): points =
  origin + R offsets, solved exactly by Kabsch (M_u stores keypoints, not frames)."""
  offsets = offsets.expand_as(points)
  rot = kabsch_rotation(offsets, points)
  origin = points.mean(dim=-2) - (rot @ offsets.mean(dim=-2)[..., None])[..., 0]
  return origin, rot


def rotation_angle(rot: torch.Tensor) -> torch.Tensor:
  """(...,) the angle (rad) of rotations (..., 3, 3)."""
  trace = rot.diagonal(dim1=-2, dim2=-1).sum(-1)
  return torch.acos(torch.clamp((trace - 1.0) / 2.0, -1.0, 1.0))


def kabsch_rotation(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
  """(..., 3, 3) the rotation R minimising sum |R (a_i - mean a) - (b_i - mean b)|^2 for point
  sets a, b (..., P, 3): the orientation change between two poses of one rigid keypoint set."""
  a0 = a - a.mean(dim=-2, keepdim=True)
  b0 = b - b.mean(dim=-2, keepdim=True)
  u, _, vh = torch.linalg.svd(a0.transpose(-1, -2) @ b0)
  d = torch.sign(torch.linalg.det(vh.transpose(-1, -2) @ u.transpose(-1, -2)))
  fix = torch.ones_like(u[..., 0])
  fix[..., -1] = d
  return vh.transpose(-1, -2) @ torch.diag_embed(fix) @ u.transpose(-1, -2)


# Observations (beyond mjlab's library terms).


def base_height_obs(env: ManagerBasedRlEnv) -> torch.Tensor:
  return base_height(env, _robot(env))[:, None]


def upper_reference_hands(env: ManagerBasedRlEnv) -> torch.Tensor:
  """(N, 18) the student's reference: the hand keypoint triples of the current M_u frame."""
  return _upper(env).hand_keypoints


def upper_reference_joints(env: ManagerBasedRlEnv) -> torch.Tensor:
  """(N, 17) the upper joint targets of the current M_u frame (student_joint only)."""
  return _upper(env).joint_pos


def amp_condition(env: ManagerBasedRlEnv) -> torch.Tensor:
  """(N, 1) 1 where the goal in force has zero velocity (the squat discriminator scores it)."""
  loco = command_term(env, LOCO_COMMAND, LocomotionCommand)
  return loco.zero_velocity.float()[:, None]


# Rewards (raw values; weights and groups in the cfg).


def lin_vel_xy_term(env: ManagerBasedRlEnv) -> torch.Tensor:
  goal = command_tensor(env, LOCO_COMMAND)
  return cwi_rewards.lin_vel_xy_reward(heading_frame_lin_vel_xy(_robot(env)), goal[:, :2])


def ang_vel_z_term(env: ManagerBasedRlEnv) -> torch.Tensor:
  goal = command_tensor(env, LOCO_COMMAND)
  return cwi_rewards.ang_vel_z_reward(_robot(env).data.root_link_ang_vel_w[:, 2], goal[:, 2])


def base_height_term(
  env: ManagerBasedRlEnv, sigma: float = cwi_rewards.BASE_HEIGHT_SIGMA_M
) -> torch.Tensor:
  goal = command_tensor(env, LOCO_COMMAND)
  return cwi_rewards.base_height_reward(base_height(env, _robot(env)), goal[:, 3], sigma)


def upper_dof_pos_term(
  env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg, sigma: float = cwi_rewards.UPPER_DOF_SIGMA_RAD
) -> torch.Tensor:
  q = _robot(env).data.joint_pos[:, asset_cfg.joint_ids]
  return cwi_rewards.upper_dof_pos_reward(q, _upper(env).ref["joint_pos"], sigma)


def tri_keypoint_term(
  env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg, sigma: float = cwi_rewards.TRI_KEYPOINT_SIGMA_M
) -> torch.Tensor:
  term = _upper(env)
  points = upper_keypoints_b(
    _robot(env), _ids(asset_cfg.body_ids, "body_ids"), term.reference.key_keypoint_offsets
  )
  return cwi_rewards.tri_keypoint_reward(points, term.ref["body_keypoints"], sigma)


def head_error_sq(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  """|q_head - q_head^cmd|^2 (the head tracking term is this with a negative weight)."""
  head = command_term(env, HEAD_COMMAND, HeadCommand)
  q = _robot(env).data.joint_pos[:, asset_cfg.joint_ids]
  return torch.sum((q - head.command) ** 2, dim=-1)


def action_rate_l2_slice(env: ManagerBasedRlEnv, start: int, stop: int) -> torch.Tensor:
  """mjlab's `action_rate_l2` on action entries [start, stop) (one body part's joints), so each
  reward group is charged only for its own joints' jitter."""
  am = env.action_manager
  return torch.sum((am.action[:, start:stop] - am.prev_action[:, start:stop]) ** 2, dim=1)


# Terminations.


def fall(env: ManagerBasedRlEnv, minimum_height: float, limit_angle: float) -> torch.Tensor:
  """Base below `minimum_height` above the ground, or tilted more than `limit_angle`."""
  low = base_height(env, _robot(env)) < minimum_height
  return low | envs_mdp.bad_orientation(env, limit_angle)


def upper_position_error(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  """(N,) mean distance (m) of the K_u links to the reference, in the base frame."""
  pos, _ = links_b(_robot(env), _ids(asset_cfg.body_ids, "body_ids"))
  return (pos - _upper(env).ref["body_pos"]).norm(dim=-1).mean(dim=-1)


def upper_far(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg, threshold: float) -> torch.Tensor:
  """The paper's failure criterion: the mean K_u distance to the reference exceeds `threshold`."""
  return upper_position_error(env, asset_cfg) > threshold


# Metrics (per step; mjlab averages them over the episode as Episode_Metrics/<name>).


def upper_rotation_error(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  """(N,) mean angle (rad) between the K_u link orientations and the reference's (base frame)."""
  _, rot = links_b(_robot(env), _ids(asset_cfg.body_ids, "body_ids"))
  ref = _upper(env).ref["body_rot"]
  return rotation_angle(ref.transpose(-1, -2) @ rot).mean(dim=-1)


def _hand_points(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  offsets = _upper(env).reference.hand_keypoint_offsets
  return hand_keypoints_b(_robot(env), _ids(asset_cfg.site_ids, "site_ids"), offsets)


def hand_position_error(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  """(N,) mean distance (m) of the two hands' keypoints to the reference's."""
  ref = _upper(env).ref["hand_keypoints"]
  return (_hand_points(env, asset_cfg) - ref).norm(dim=-1).mean(dim=(-1, -2))


def hand_rotation_error(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  """(N,) mean angle (rad) between each hand's orientation and the reference's, from their
  keypoint triples (the reference stores keypoints, not frames)."""
  ref = _upper(env).ref["hand_keypoints"]
  return rotation_angle(kabsch_rotation(_hand_points(env, asset_cfg), ref)).mean(dim=-1)


def lin_vel_error(env: ManagerBasedRlEnv) -> torch.Tensor:
  goal = command_tensor(env, LOCO_COMMAND)
  return (heading_frame_lin_vel_xy(_robot(env)) - goal[:, :2]).norm(dim=-1)


def yaw_rate_error(env: ManagerBasedRlEnv) -> torch.Tensor:
  goal = command_tensor(env, LOCO_COMMAND)
  return (_robot(env).data.root_link_ang_vel_w[:, 2] - goal[:, 2]).abs()


def height_error(env: ManagerBasedRlEnv) -> torch.Tensor:
  goal = command_tensor(env, LOCO_COMMAND)
  return (base_height(env, _robot(env)) - goal[:, 3]).abs()


def head_error(env: ManagerBasedRlEnv, asset_cfg: SceneEntityCfg) -> torch.Tensor:
  """(N,) RMS neck joint error (rad)."""
  n = len(_ids(asset_cfg.joint_ids, "joint_ids"))
  return torch.sqrt(head_error_sq(env, asset_cfg) / n)
