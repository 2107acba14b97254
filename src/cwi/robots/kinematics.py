"""Batched, differentiable forward kinematics of a robot built from its compiled MuJoCo model.

Used by retargeting (gradients through whole clips at once) and by dataset building. Bodies are
processed level by level (all bodies at the same tree depth in one batched step), so a 31-DoF
humanoid costs about a dozen batched matrix products per call, whatever the number of frames.
Supported trees: one free joint on the root body, at most one hinge joint on every other body
(Oli, G1 and most humanoid MJCFs).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import mujoco
import numpy as np
import torch


@dataclass(frozen=True)
class _Level:
  bodies: torch.Tensor
  """Body indices (into `RobotKinematics.body_names`) at this depth."""
  parent_slots: torch.Tensor
  """Where each body's parent sits in the previous level's arrays."""
  offset_pos: torch.Tensor
  offset_rot: torch.Tensor
  joint_index: torch.Tensor
  """Index into q of each body's hinge; -1 for welded bodies."""
  anchor: torch.Tensor
  # Derived once at build time rather than per call:
  hinge: torch.Tensor
  """Bodies of this level that have a hinge."""
  has_hinge: bool
  axis_skew: torch.Tensor
  """[axis]x and its square, for Rodrigues' formula."""
  axis_skew_sq: torch.Tensor
  has_anchor: bool
  """Whether any hinge is anchored off its body origin."""


class RobotKinematics:
  """Forward kinematics for `q` in model joint order (`joint_names`, as mjlab orders an entity)."""

  def __init__(self, model: mujoco.MjModel, dtype: torch.dtype = torch.float32) -> None:
    self.dtype = dtype
    bodies = list(range(1, model.nbody))
    root = bodies[0]
    if model.body_jntnum[root] != 1 or model.jnt_type[model.body_jntadr[root]] != 0:
      raise ValueError("the root body must have exactly one free joint")
    self.body_names = tuple(model.body(b).name for b in bodies)
    hinges = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    if len(hinges) != model.njnt - 1:
      raise ValueError("only hinge joints are supported below the free root")
    self.joint_names = tuple(model.joint(j).name for j in hinges)
    self.joint_lower = torch.tensor(model.jnt_range[hinges, 0], dtype=dtype)
    self.joint_upper = torch.tensor(model.jnt_range[hinges, 1], dtype=dtype)
    self.joint_body = torch.tensor([int(model.jnt_bodyid[j]) - 1 for j in hinges])
    """Body index (into `body_names`) each joint moves."""
    self.joint_axis = torch.tensor(model.jnt_axis[hinges], dtype=dtype)
    self.joint_anchor = torch.tensor(model.jnt_pos[hinges], dtype=dtype)
    """Hinge axis and anchor in the joint's body frame."""
    moves = np.zeros((len(bodies), len(hinges)), dtype=bool)
    for slot, j in enumerate(hinges):
      b = int(model.jnt_bodyid[j])
      for d in bodies:
        a = d
        while a > 0 and a != b:
          a = int(model.body_parentid[a])
        moves[d - 1, slot] = a == b
    self.ancestor_mask = torch.tensor(moves)
    """(B, num_joints) True where the joint moves the body."""
    joint_of_body = {}
    for slot, j in enumerate(hinges):
      body = int(model.jnt_bodyid[j])
      if body in joint_of_body:
        raise ValueError(f"body '{model.body(body).name}' has more than one joint")
      joint_of_body[body] = slot

    depth = {root: 0}
    for b in bodies[1:]:
      depth[b] = depth[int(model.body_parentid[b])] + 1
    self._slot: dict[int, tuple[int, int]] = {root: (0, 0)}
    levels_of: list[list[int]] = [[root]]
    for b in bodies[1:]:
      while len(levels_of) <= depth[b]:
        levels_of.append([])
      self._slot[b] = (depth[b], len(levels_of[depth[b]]))
      levels_of[depth[b]].append(b)
    self._levels: list[_Level] = []
    for level_bodies in levels_of[1:]:
      quats = model.body_quat[level_bodies]
      rots = np.zeros((len(level_bodies), 9))
      for i, q in enumerate(quats):
        mujoco.mju_quat2Mat(rots[i], q)
      joints = [joint_of_body.get(b, -1) for b in level_bodies]
      axes = [model.jnt_axis[hinges[j]] if j >= 0 else np.zeros(3) for j in joints]
      anchors = [model.jnt_pos[hinges[j]] if j >= 0 else np.zeros(3) for j in joints]
      skew = _skew(torch.tensor(np.asarray(axes), dtype=dtype))
      self._levels.append(
        _Level(
          bodies=torch.tensor([b - 1 for b in level_bodies]),
          parent_slots=torch.tensor(
            [self._slot[int(model.body_parentid[b])][1] for b in level_bodies]
          ),
          offset_pos=torch.tensor(model.body_pos[level_bodies], dtype=dtype),
          offset_rot=torch.tensor(rots.reshape(-1, 3, 3), dtype=dtype),
          joint_index=torch.tensor(joints),
          anchor=torch.tensor(np.asarray(anchors), dtype=dtype),
          hinge=torch.tensor(joints) >= 0,
          has_hinge=any(j >= 0 for j in joints),
          axis_skew=skew,
          axis_skew_sq=skew @ skew,
          has_anchor=bool(np.any(np.asarray(anchors) != 0)),
        )
      )
    self._order = torch.tensor(
      [self._slot_flat_index(b, levels_of) for b in bodies], dtype=torch.long
    )

  @staticmethod
  def _slot_flat_index(body: int, levels_of: list[list[int]]) -> int:
    offset = 0
    for level in levels_of:
      if body in level:
        return offset + level.index(body)
      offset += len(level)
    raise AssertionError(body)

  def to(self, device: str | torch.device) -> RobotKinematics:
    """Move every tensor (levels, order, limits) to `device`, in place; returns self."""

    def move(level: _Level) -> _Level:
      return replace(
        level,
        **{
          f.name: getattr(level, f.name).to(device)
          for f in fields(level)
          if isinstance(getattr(level, f.name), torch.Tensor)
        },
      )

    self._levels = [move(level) for level in self._levels]
    self._order = self._order.to(device)
    for name in ("joint_lower", "joint_upper", "joint_body", "joint_axis", "joint_anchor"):
      setattr(self, name, getattr(self, name).to(device))
    self.ancestor_mask = self.ancestor_mask.to(device)
    return self

  @property
  def num_joints(self) -> int:
    return len(self.joint_names)

  def body_index(self, name: str) -> int:
    try:
      return self.body_names.index(name)
    except ValueError:
      raise KeyError(f"no body '{name}' in the model") from None

  def forward(
    self, root_pos: torch.Tensor, root_rot: torch.Tensor, q: torch.Tensor
  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Body positions (N, B, 3) and rotation matrices (N, B, 3, 3), bodies in `body_names` order.

    root_pos (N, 3), root_rot (N, 3, 3) world pose of the root body; q (N, num_joints).
    """
    pos_levels = [root_pos[:, None]]
    rot_levels = [root_rot[:, None]]
    n = q.shape[0]
    eye = torch.eye(3, dtype=q.dtype, device=q.device)
    for level in self._levels:
      parent_pos = pos_levels[-1][:, level.parent_slots]
      parent_rot = rot_levels[-1][:, level.parent_slots]
      fixed_rot = parent_rot @ level.offset_rot
      pos = parent_pos + torch.einsum("nbij,bj->nbi", parent_rot, level.offset_pos)
      if level.has_hinge:
        angle = torch.where(level.hinge, q[:, level.joint_index.clamp(min=0)], 0.0)
        s, c = torch.sin(angle)[..., None, None], torch.cos(angle)[..., None, None]
        joint_rot = eye + s * level.axis_skew + (1.0 - c) * level.axis_skew_sq
        rot = fixed_rot @ joint_rot
        if level.has_anchor:
          # A hinge anchored away from the body origin moves the origin as it turns.
          pos = pos + torch.einsum("nbij,bj->nbi", fixed_rot - rot, level.anchor)
      else:
        rot = fixed_rot.expand(n, -1, -1, -1)
      pos_levels.append(pos)
      rot_levels.append(rot)
    positions = torch.cat(pos_levels, dim=1)[:, self._order]
    rotations = torch.cat(rot_levels, dim=1)[:, self._order]
    return positions, rotations


def _skew(v: torch.Tensor) -> torch.Tensor:
  zero = torch.zeros_like(v[..., 0])
  x, y, z = v[..., 0], v[..., 1], v[..., 2]
  return torch.stack(
    [
      torch.stack([zero, -z, y], -1),
      torch.stack([z, zero, -x], -1),
      torch.stack([-y, x, zero], -1),
    ],
    -2,
  )
