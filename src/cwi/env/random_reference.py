"""Upper-body references from random joint targets instead of M_u: a target per joint every
`resample_s`, linearly interpolated in between, as HOMIE trains its upper body. The rest of the
reference (K_u link poses and keypoints, hand keypoints, all in the base frame) is the robot's own
forward kinematics of the interpolated targets, so every reward and metric reads the same fields
as with M_u.

`RandomUpperTargets._sample` draws uniformly within the soft limits. HOMIE* and the w/o AMASS-up
ablation both train on `cwi.baselines.homie.HomieUpperTargets`, which overrides `_sample` with
HOMIE's action-ratio curriculum (targets next to q0 first, widened as the tracking reward allows).
"""

from __future__ import annotations

import numpy as np
import torch

from cwi.datasets.upper import UpperLayout
from cwi.robots import get_robot
from cwi.robots.kinematics import RobotKinematics

RESAMPLE_S = 1.0


class UpperTargetKinematics:
  """The upper reference in M_u's fields (float32, base frame) of given upper joint targets: the
  robot's forward kinematics of them, the rest of the robot at q0 and its base at the origin."""

  def __init__(self, robot: str, device: str | torch.device) -> None:
    spec = get_robot(robot)
    layout = UpperLayout.from_spec(spec)
    self.kinematics = RobotKinematics(spec.compile_raw_model()).to(device)
    names = self.kinematics.joint_names
    self.upper_cols = torch.tensor([names.index(j) for j in spec.upper_joints], device=device)
    nominal = spec.nominal_pose()
    self.q0 = torch.tensor([nominal.get(j, 0.0) for j in names], device=device)
    self.upper_q0 = self.q0[self.upper_cols]
    """(17,) the nominal pose of the upper joints."""
    self.key_bodies = [self.kinematics.body_index(b) for b in layout.key_bodies]
    self.hand_bodies = [self.kinematics.body_index(b) for b in layout.hand_bodies]
    f32 = {"dtype": torch.float32, "device": device}
    self.key_offsets = torch.as_tensor(layout.key_offsets, **f32)
    self.site_pos = torch.as_tensor(layout.site_pos, **f32)
    self.site_rot = torch.as_tensor(layout.site_rot, **f32)
    self.hand_offsets = torch.as_tensor(np.asarray(layout.hand_offsets), **f32)
    self.device = device

  def fields(self, joint_pos: torch.Tensor, joint_vel: torch.Tensor) -> dict[str, torch.Tensor]:
    """(N, 17) upper joint targets and their velocities -> the reference's fields."""
    n = joint_pos.shape[0]
    q = self.q0.expand(n, -1).clone()
    q[:, self.upper_cols] = joint_pos
    eye = torch.eye(3, device=self.device).expand(n, -1, -1)
    pos, rot = self.kinematics.forward(torch.zeros(n, 3, device=self.device), eye, q)
    body_pos, body_rot = pos[:, self.key_bodies], rot[:, self.key_bodies]
    hand_rot = rot[:, self.hand_bodies] @ self.site_rot
    hand_origin = pos[:, self.hand_bodies] + torch.einsum(
      "nhij,hj->nhi", rot[:, self.hand_bodies], self.site_pos
    )
    return {
      "joint_pos": joint_pos,
      "joint_vel": joint_vel,
      "body_pos": body_pos,
      "body_rot": body_rot,
      "body_rot6d": torch.cat([body_rot[..., :, 0], body_rot[..., :, 1]], dim=-1),
      "body_keypoints": body_pos[..., None, :]
      + torch.einsum("nkij,pj->nkpi", body_rot, self.key_offsets),
      "hand_keypoints": hand_origin[..., None, :]
      + torch.einsum("nhij,hpj->nhpi", hand_rot, self.hand_offsets),
    }


class RandomUpperTargets:
  """Per env: the previous and next target and the time since the previous one."""

  def __init__(
    self,
    robot: str,
    soft_limits: torch.Tensor,
    step_dt: float,
    num_envs: int,
    device: str | torch.device,
    resample_s: float = RESAMPLE_S,
  ) -> None:
    self.fk = UpperTargetKinematics(robot, device)
    self.low, self.high = soft_limits[:, 0].to(device), soft_limits[:, 1].to(device)
    self.steps_per_target = max(1, round(resample_s / step_dt))
    self.step_dt = step_dt
    self.device = device
    self.previous = self._sample(num_envs)
    self.next = self._sample(num_envs)
    self.phase = torch.zeros(num_envs, dtype=torch.long, device=device)

  def _sample(self, n: int) -> torch.Tensor:
    return self.low + torch.rand(n, len(self.low), device=self.device) * (self.high - self.low)

  def reset(self, env_ids: torch.Tensor) -> None:
    self.previous[env_ids] = self._sample(len(env_ids))
    self.next[env_ids] = self._sample(len(env_ids))
    self.phase[env_ids] = 0

  def advance(self, running: torch.Tensor) -> None:
    """One env step for the `running` envs; a target reached becomes the previous one."""
    self.phase += running.long()
    done = self.phase >= self.steps_per_target
    if done.any():
      ids = done.nonzero().flatten()
      self.previous[ids] = self.next[ids]
      self.next[ids] = self._sample(len(ids))
      self.phase[ids] = 0

  def frames(self) -> dict[str, torch.Tensor]:
    """The reference in M_u's fields (float32, base frame) for every env."""
    alpha = (self.phase.float() / self.steps_per_target)[:, None]
    joint_pos = self.previous + alpha * (self.next - self.previous)
    joint_vel = (self.next - self.previous) / (self.steps_per_target * self.step_dt)
    return self.fk.fields(joint_pos, joint_vel)


class NominalUpperTargets(RandomUpperTargets):
  """The nominal pose held still (every target q0, zero velocity), with its FK as the rest of the
  reference: a legs-first curriculum stage (`cwi train --upper-reference nominal`, the CPU
  recipe's, not the paper's), where the arms neither move nor swing the base while the legs learn
  to balance and step."""

  def _sample(self, n: int) -> torch.Tensor:
    return self.fk.upper_q0.expand(n, -1).clone()
