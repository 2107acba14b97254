"""Robot-state features defined once for every consumer: the AMP lower-body state.

The discriminators compare windows of this state from the policy's rollouts (the env, torch, on
the GPU) with windows from the curated clips of M_l (`cwi.datasets.lower`, built offline). Both
call `lower_body_state`, so the two sides cannot drift apart. It has no upper-body input at all:
the style prior stays purely lower-body (paper Sec. III).

Per frame, in the heading frame (the base's yaw only): base planar linear velocity (2), yaw rate
(1), base height (1), lower joint angles and velocities (12 + 12 for Oli and G1), hip/knee/ankle
link positions relative to the base (K x 3) and orientations as 6-D rotations (K x 6: the first two
columns of R_heading^T R_link).

`base_reset_state` adds what an episode reset from an M_l frame needs beyond that (RESET_FEATURES):
the base orientation in the heading frame as a 6-D rotation, the base angular velocity in the
heading frame and the world-vertical base velocity. They are stored in M_l but never enter the
discriminator input (`stack_features` takes LOWER_STATE_FEATURES only).
"""

from __future__ import annotations

import torch

LOWER_STATE_FEATURES = (
  "base_lin_vel",
  "yaw_rate",
  "base_height",
  "joint_pos",
  "joint_vel",
  "body_pos",
  "body_rot6d",
)

RESET_FEATURES = ("base_rot6d", "base_ang_vel", "base_lin_vel_z")
"""Reset-only features: what setting the base from a frame needs, never an AMP input."""


def heading_rotation(rot: torch.Tensor) -> torch.Tensor:
  """(..., 3, 3) rotations about world z by the heading (x axis projected on the ground)."""
  yaw = torch.atan2(rot[..., 1, 0], rot[..., 0, 0])
  c, s = torch.cos(yaw), torch.sin(yaw)
  zero, one = torch.zeros_like(yaw), torch.ones_like(yaw)
  return torch.stack(
    [
      torch.stack([c, -s, zero], -1),
      torch.stack([s, c, zero], -1),
      torch.stack([zero, zero, one], -1),
    ],
    -2,
  )


def lower_body_state(
  base_pos_w: torch.Tensor,
  base_rot_w: torch.Tensor,
  base_lin_vel_w: torch.Tensor,
  base_ang_vel_w: torch.Tensor,
  joint_pos: torch.Tensor,
  joint_vel: torch.Tensor,
  link_pos_w: torch.Tensor,
  link_rot_w: torch.Tensor,
) -> dict[str, torch.Tensor]:
  """The lower-body state of N frames (see the module docstring), feature by feature.

  base_pos_w (N, 3), base_rot_w (N, 3, 3), base_lin_vel_w / base_ang_vel_w (N, 3) world frame;
  joint_pos / joint_vel (N, J) lower joints; link_pos_w (N, K, 3), link_rot_w (N, K, 3, 3).
  """
  heading = heading_rotation(base_rot_w)
  heading_t = heading.transpose(-1, -2)
  lin_vel = (heading_t @ base_lin_vel_w[..., None])[..., 0]
  rel = link_pos_w - base_pos_w[:, None]
  link_rot = heading_t[:, None] @ link_rot_w
  return {
    "base_lin_vel": lin_vel[:, :2],
    "yaw_rate": base_ang_vel_w[:, 2:3],
    "base_height": base_pos_w[:, 2:3],
    "joint_pos": joint_pos,
    "joint_vel": joint_vel,
    "body_pos": (heading_t[:, None] @ rel[..., None])[..., 0],
    "body_rot6d": torch.cat([link_rot[..., :, 0], link_rot[..., :, 1]], dim=-1),
  }


def base_reset_state(
  base_rot_w: torch.Tensor, base_ang_vel_w: torch.Tensor, base_lin_vel_w: torch.Tensor
) -> dict[str, torch.Tensor]:
  """The reset-only base state (RESET_FEATURES) of frames, batched over leading axes.

  base_rot_w (..., 3, 3), base_ang_vel_w / base_lin_vel_w (..., 3) world frame. Returns
  `base_rot6d` (..., 6), first then second column of Rz(yaw)^T R_base; `base_ang_vel` (..., 3),
  Rz(yaw)^T w_world; `base_lin_vel_z` (..., 1), the world-vertical velocity.
  """
  heading_t = heading_rotation(base_rot_w).transpose(-1, -2)
  rot = heading_t @ base_rot_w
  return {
    "base_rot6d": torch.cat([rot[..., :, 0], rot[..., :, 1]], dim=-1),
    "base_ang_vel": (heading_t @ base_ang_vel_w[..., None])[..., 0],
    "base_lin_vel_z": base_lin_vel_w[..., 2:3],
  }


def stack_features(features: dict[str, torch.Tensor]) -> torch.Tensor:
  """(N, D): the features flattened and concatenated in `LOWER_STATE_FEATURES` order."""
  n = features["joint_pos"].shape[0]
  return torch.cat([features[f].reshape(n, -1) for f in LOWER_STATE_FEATURES], dim=1)
