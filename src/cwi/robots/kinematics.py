"""Batched forward kinematics of a robot built from its compiled MuJoCo model, in numpy or torch.

`KinematicTree` (numpy, no torch import) serves retargeting: its workers start without torch.
`RobotKinematics` holds the same tree as torch tensors on any device (differentiable) for the
environment's code. Both run one `_forward`. Bodies are processed level by level (all bodies at the
same tree depth in one batched step), so a 31-DoF humanoid costs about a dozen batched matrix
products per call, whatever the number of frames. Supported trees: one free joint on the root body,
at most one hinge joint on every other body (Oli, G1 and most humanoid MJCFs).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from types import ModuleType
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

if TYPE_CHECKING:
  import torch


@dataclass(frozen=True)
class _Level:
  """One depth of the tree; arrays are numpy in `KinematicTree`, tensors in `RobotKinematics`."""

  parent_slots: Any
  """Where each body's parent sits in the previous level's arrays."""
  offset_pos: Any
  offset_rot: Any
  joint_index: Any
  """Index into q of each body's hinge (0 for welded bodies, masked by `hinge`)."""
  hinge: Any
  """Bodies of this level that have a hinge."""
  anchor: Any
  axis_skew: Any
  """[axis]x and its square, for Rodrigues' formula (derived once, not per call)."""
  axis_skew_sq: Any
  identity: Any
  has_hinge: bool
  has_anchor: bool
  """Whether any hinge is anchored off its body origin."""


class KinematicTree:
  """Forward kinematics in numpy (float64) for `q` in model joint order (`joint_names`, as mjlab
  orders an entity)."""

  def __init__(self, model: mujoco.MjModel) -> None:
    bodies = list(range(1, model.nbody))
    root = bodies[0]
    if model.body_jntnum[root] != 1 or model.jnt_type[model.body_jntadr[root]] != 0:
      raise ValueError("the root body must have exactly one free joint")
    self.body_names = tuple(model.body(b).name for b in bodies)
    hinges = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    if len(hinges) != model.njnt - 1:
      raise ValueError("only hinge joints are supported below the free root")
    self.joint_names = tuple(model.joint(j).name for j in hinges)
    self.joint_lower = model.jnt_range[hinges, 0].astype(float)
    self.joint_upper = model.jnt_range[hinges, 1].astype(float)
    self.joint_body = np.array([int(model.jnt_bodyid[j]) - 1 for j in hinges])
    """Body index (into `body_names`) each joint moves."""
    self.joint_axis = model.jnt_axis[hinges].astype(float)
    self.joint_anchor = model.jnt_pos[hinges].astype(float)
    """Hinge axis and anchor in the joint's body frame."""
    moves = np.zeros((len(bodies), len(hinges)), dtype=bool)
    for slot, j in enumerate(hinges):
      b = int(model.jnt_bodyid[j])
      for d in bodies:
        a = d
        while a > 0 and a != b:
          a = int(model.body_parentid[a])
        moves[d - 1, slot] = a == b
    self.ancestor_mask = moves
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
    slot_of: dict[int, int] = {root: 0}
    levels_of: list[list[int]] = [[root]]
    for b in bodies[1:]:
      while len(levels_of) <= depth[b]:
        levels_of.append([])
      slot_of[b] = len(levels_of[depth[b]])
      levels_of[depth[b]].append(b)
    self.levels: list[_Level] = []
    for level_bodies in levels_of[1:]:
      rots = np.zeros((len(level_bodies), 9))
      for i, quat in enumerate(model.body_quat[level_bodies]):
        mujoco.mju_quat2Mat(rots[i], quat)
      joints = np.array([joint_of_body.get(b, -1) for b in level_bodies])
      axes = np.array([model.jnt_axis[hinges[j]] if j >= 0 else np.zeros(3) for j in joints])
      anchors = np.array([model.jnt_pos[hinges[j]] if j >= 0 else np.zeros(3) for j in joints])
      skew = _skew(axes)
      self.levels.append(
        _Level(
          parent_slots=np.array([slot_of[int(model.body_parentid[b])] for b in level_bodies]),
          offset_pos=model.body_pos[level_bodies].astype(float),
          offset_rot=rots.reshape(-1, 3, 3),
          joint_index=np.maximum(joints, 0),
          hinge=joints >= 0,
          anchor=anchors,
          axis_skew=skew,
          axis_skew_sq=skew @ skew,
          identity=np.eye(3),
          has_hinge=bool(np.any(joints >= 0)),
          has_anchor=bool(np.any(anchors != 0)),
        )
      )
    flat = {b: i for i, b in enumerate(b for level in levels_of for b in level)}
    self.order = np.array([flat[b] for b in bodies])
    """Where each body (in `body_names` order) sits in the levels laid end to end."""

  @property
  def num_joints(self) -> int:
    return len(self.joint_names)

  def body_index(self, name: str) -> int:
    try:
      return self.body_names.index(name)
    except ValueError:
      raise KeyError(f"no body '{name}' in the model") from None

  def forward(
    self, root_pos: np.ndarray, root_rot: np.ndarray, q: np.ndarray
  ) -> tuple[np.ndarray, np.ndarray]:
    """Body positions (N, B, 3) and rotation matrices (N, B, 3, 3), bodies in `body_names` order.

    root_pos (N, 3), root_rot (N, 3, 3) world pose of the root body; q (N, num_joints).
    """
    return _forward(self.levels, self.order, root_pos, root_rot, q, np)


def _forward(
  levels: list[_Level], order: Any, root_pos: Any, root_rot: Any, q: Any, xp: ModuleType
):
  """The tree walk, written once for numpy and torch (`xp`): both spell these operations alike."""
  pos_levels = [root_pos[:, None]]
  rot_levels = [root_rot[:, None]]
  for level in levels:
    parent_pos = pos_levels[-1][:, level.parent_slots]
    parent_rot = rot_levels[-1][:, level.parent_slots]
    rot = parent_rot @ level.offset_rot
    pos = parent_pos + xp.einsum("nbij,bj->nbi", parent_rot, level.offset_pos)
    if level.has_hinge:
      angle = xp.where(level.hinge, q[:, level.joint_index], 0.0)
      s, c = xp.sin(angle)[..., None, None], xp.cos(angle)[..., None, None]
      joint_rot = level.identity + s * level.axis_skew + (1.0 - c) * level.axis_skew_sq
      fixed_rot, rot = rot, rot @ joint_rot
      if level.has_anchor:
        # A hinge anchored away from the body origin moves the origin as it turns.
        pos = pos + xp.einsum("nbij,bj->nbi", fixed_rot - rot, level.anchor)
    pos_levels.append(pos)
    rot_levels.append(rot)
  positions = xp.concatenate(pos_levels, axis=1)[:, order]
  rotations = xp.concatenate(rot_levels, axis=1)[:, order]
  return positions, rotations


class RobotKinematics:
  """`KinematicTree` as torch tensors (any device, differentiable), for the environment's code."""

  def __init__(self, model: mujoco.MjModel, dtype: torch.dtype | None = None) -> None:
    import torch

    self.dtype = dtype or torch.float32
    tree = KinematicTree(model)
    self.body_names, self.joint_names = tree.body_names, tree.joint_names
    self.joint_lower = torch.tensor(tree.joint_lower, dtype=self.dtype)
    self.joint_upper = torch.tensor(tree.joint_upper, dtype=self.dtype)
    self.joint_body = torch.tensor(tree.joint_body)
    self.joint_axis = torch.tensor(tree.joint_axis, dtype=self.dtype)
    self.joint_anchor = torch.tensor(tree.joint_anchor, dtype=self.dtype)
    self.ancestor_mask = torch.tensor(tree.ancestor_mask)
    self._levels = [_tensors(level, self.dtype) for level in tree.levels]
    self._order = torch.tensor(tree.order)
    self.body_index = tree.body_index

  def to(self, device: str | torch.device) -> RobotKinematics:
    """Move every tensor (levels, order, limits) to `device`, in place; returns self."""
    self._levels = [_tensors(level, self.dtype, device) for level in self._levels]
    self._order = self._order.to(device)
    for name in ("joint_lower", "joint_upper", "joint_body", "joint_axis", "joint_anchor"):
      setattr(self, name, getattr(self, name).to(device))
    self.ancestor_mask = self.ancestor_mask.to(device)
    return self

  @property
  def num_joints(self) -> int:
    return len(self.joint_names)

  def forward(
    self, root_pos: torch.Tensor, root_rot: torch.Tensor, q: torch.Tensor
  ) -> tuple[torch.Tensor, torch.Tensor]:
    """As `KinematicTree.forward`, on tensors."""
    import torch

    return _forward(self._levels, self._order, root_pos, root_rot, q, torch)


def _tensors(level: _Level, dtype: torch.dtype, device: Any = None) -> _Level:
  import torch

  def convert(value: Any) -> Any:
    if isinstance(value, bool):
      return value
    array = torch.as_tensor(value)
    return array.to(device=device, dtype=dtype if array.is_floating_point() else None)

  return replace(level, **{f.name: convert(getattr(level, f.name)) for f in fields(level)})


def _skew(v: np.ndarray) -> np.ndarray:
  zero = np.zeros_like(v[..., 0])
  x, y, z = v[..., 0], v[..., 1], v[..., 2]
  return np.stack(
    [
      np.stack([zero, -z, y], -1),
      np.stack([z, zero, -x], -1),
      np.stack([-y, x, zero], -1),
    ],
    -2,
  )
