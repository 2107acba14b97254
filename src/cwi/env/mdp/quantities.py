"""Robot-side quantities in the frames the datasets use (base, heading), and the terms' helpers."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from mjlab.utils.lab_api.math import matrix_from_quat

from cwi.env.commands import (
  UPPER_COMMAND,
  UpperReferenceCommand,
  command_term,
)

if TYPE_CHECKING:
  from mjlab.entity import Entity
  from mjlab.envs import ManagerBasedRlEnv


def robot_of(env: ManagerBasedRlEnv) -> Entity:
  return env.scene["robot"]


def upper_reference(env: ManagerBasedRlEnv) -> UpperReferenceCommand:
  return command_term(env, UPPER_COMMAND, UpperReferenceCommand)


def id_list(ids: list[int] | slice, what: str) -> list[int]:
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
