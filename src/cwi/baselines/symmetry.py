"""Left/right mirror maps of a humanoid and rsl_rl's symmetry augmentation for the CWI tasks.

The mirror is the reflection y -> -y of the base frame (the sagittal plane). Everything is derived
from the robot's model, nothing is listed by hand:

- joints: a `left_*` joint swaps with its `right_*` namesake, any other joint (waist, neck) is its
  own partner; the sign comes from the joint axes at q = 0: the mirrored joint turns about the
  reflected axis, an axial vector (-x, y, -z), so sign = a_j . (-M a_partner). For Oli and G1 this
  gives the naming rule (roll and yaw flip, pitch and knee keep; tested), also for G1's tilted
  hip and shoulder axes, and it fails loudly for a joint without a mirror image;
- frames (K_u links, hand frames): the partner's position reflected, its orientation M R_p E with
  the constant improper E = R_p(0)^T M R_b(0), which is how the two sides' frames relate at q = 0.

`mirror_augmentation` is the `data_augmentation_func` of rsl_rl's `Symmetry` extension
(`algorithm.symmetry_cfg`): it mirrors the observation groups the learner reads, term by term
(the layout comes from the env's observation manager), and the actions (the joints of the env's
action terms). The model must be mirror symmetric at q = 0 (the tests check it by FK).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

import torch
from tensordict import TensorDict

from cwi.robots import get_robot
from cwi.robots.kinematics import RobotKinematics

REFLECTION = torch.diag(torch.tensor([1.0, -1.0, 1.0]))
VECTOR = (1.0, -1.0, 1.0)
"""Componentwise mirror of a polar vector (positions, linear velocity, gravity)."""
AXIAL = (-1.0, 1.0, -1.0)
"""Componentwise mirror of an axial vector (angular velocity, rotation axes)."""
AXIS_TOLERANCE = 1e-3
SIDE_PREFIXES = (("left_", "right_"), ("right_", "left_"))


def mirror_name(name: str) -> str:
  """The mirror image's name: left_* <-> right_*; other names are their own image."""
  for side, other in SIDE_PREFIXES:
    if name.startswith(side):
      return other + name[len(side) :]
  return name


def _partners(names: Sequence[str]) -> tuple[int, ...]:
  index = {n: i for i, n in enumerate(names)}
  missing = [n for n in names if mirror_name(n) not in index]
  if missing:
    raise ValueError(f"no mirror partner among the given names for {missing}")
  return tuple(index[mirror_name(n)] for n in names)


@dataclass(frozen=True)
class JointMirror:
  """x' = sign * x[perm] over the last axis (joint positions, velocities, actions, targets)."""

  names: tuple[str, ...]
  perm: tuple[int, ...]
  sign: tuple[float, ...]

  def __call__(self, x: torch.Tensor) -> torch.Tensor:
    perm = torch.as_tensor(self.perm, device=x.device)
    return x[..., perm] * torch.as_tensor(self.sign, dtype=x.dtype, device=x.device)


@dataclass(frozen=True)
class FrameMirror:
  """Mirrored poses of a set of frames: p'_b = M p_p, R'_b = M R_p E_b (p the partner of b)."""

  names: tuple[str, ...]
  perm: tuple[int, ...]
  flip: torch.Tensor
  """(F, 3, 3) E_b."""

  def __call__(self, pos: torch.Tensor, rot: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """pos (..., F, 3), rot (..., F, 3, 3) in the base frame."""
    perm = torch.as_tensor(self.perm, device=pos.device)
    m = REFLECTION.to(rot)
    vector = torch.as_tensor(VECTOR, dtype=pos.dtype, device=pos.device)
    return pos[..., perm, :] * vector, m @ rot[..., perm, :, :] @ self.flip.to(rot)


class RobotMirror:
  """The mirror maps of one robot, from its raw model's kinematics at q = 0, root at identity."""

  def __init__(self, robot: str) -> None:
    self.spec = get_robot(robot)
    self.kinematics = RobotKinematics(self.spec.compile_raw_model())
    kin = self.kinematics
    pos, rot = kin.forward(torch.zeros(1, 3), torch.eye(3)[None], torch.zeros(1, kin.num_joints))
    base = kin.body_index(self.spec.base_body)
    base_rot_t = rot[0, base].T
    # Everything in the base frame (the root may be another body than the base).
    self.body_pos = (pos[0] - pos[0, base]) @ base_rot_t.T
    self.body_rot = base_rot_t @ rot[0]
    self.joint_axis = torch.einsum("jab,jb->ja", self.body_rot[kin.joint_body], kin.joint_axis)

  def joints(self, names: Sequence[str] | None = None) -> JointMirror:
    """The mirror of joint vectors over `names` (default: the robot's policy order)."""
    names = tuple(self.spec.joint_names if names is None else names)
    perm = _partners(names)
    axial = torch.tensor(AXIAL)
    signs = []
    for name, partner in zip(names, perm, strict=True):
      a = self.joint_axis[self.kinematics.joint_names.index(name)]
      b = self.joint_axis[self.kinematics.joint_names.index(names[partner])]
      dot = float(a @ (axial * b))
      if abs(abs(dot) - 1.0) > AXIS_TOLERANCE:
        raise ValueError(
          f"robot '{self.spec.name}': joint '{name}' has no mirror image (axis {a.tolist()}, "
          f"reflected partner axis {(axial * b).tolist()})"
        )
      signs.append(1.0 if dot > 0 else -1.0)
    return JointMirror(names, perm, tuple(signs))

  def frames(self, names: Sequence[str], local_rot: torch.Tensor | None = None) -> FrameMirror:
    """The mirror of poses of the bodies `names`, or of frames fixed on them with orientations
    `local_rot` (F, 3, 3) in their body (the hand sites)."""
    names = tuple(names)
    perm = _partners(names)
    rot = self.body_rot[[self.kinematics.body_index(n) for n in names]]
    if local_rot is not None:
      rot = rot @ local_rot.to(rot)
    m = REFLECTION.to(rot)
    flip = rot[list(perm)].transpose(-1, -2) @ m @ rot
    return FrameMirror(names, perm, flip)


@cache
def robot_mirror(robot: str) -> RobotMirror:
  return RobotMirror(robot)


def rot6d_to_matrix(x: torch.Tensor) -> torch.Tensor:
  """(..., 6) the first two columns of rotations, as M_u stores them -> (..., 3, 3)."""
  c1, c2 = x[..., :3], x[..., 3:6]
  return torch.stack([c1, c2, torch.cross(c1, c2, dim=-1)], dim=-1)


def keypoints(pos: torch.Tensor, rot: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
  """(..., F, P, 3) points fixed in frames (..., F, 3) / (..., F, 3, 3); offsets (F, P, 3)."""
  return pos[..., None, :] + torch.einsum("...fij,fpj->...fpi", rot, offsets.to(rot))


Mirror = Callable[[torch.Tensor], torch.Tensor]
"""Mirror of one observation term's frame (..., D)."""


class TaskMirror:
  """The mirror of a CWI env's observation terms and actions (one robot, one task layout).

  `key_offsets` (K, 3, 3) and `hand_offsets` (2, 3, 3) are the keypoints of the K_u links and
  the hand frames in their frames (the reference's); `action_joints` the joints of the actions.
  """

  def __init__(
    self,
    robot: str,
    action_joints: Sequence[str],
    key_offsets: torch.Tensor,
    hand_offsets: torch.Tensor,
  ) -> None:
    from cwi.datasets.upper import UpperLayout
    from cwi.robots.spec import UPPER_KEY_ROLES

    mirror = robot_mirror(robot)
    spec = mirror.spec
    layout = UpperLayout.from_spec(spec)
    self.all_joints = mirror.joints()
    self.upper_joints = mirror.joints(spec.upper_joints)
    self.head_joints = mirror.joints(spec.head_joints) if spec.has_head else None
    self.actions = mirror.joints(action_joints)
    self.key_frames = mirror.frames([spec.upper_key_bodies[r] for r in UPPER_KEY_ROLES])
    site_rot = torch.as_tensor(layout.site_rot, dtype=torch.float32)
    self.hand_frames = mirror.frames(layout.hand_bodies, site_rot)
    self.key_offsets = key_offsets.float().cpu()
    self.hand_offsets = hand_offsets.float().cpu()
    self.feet = _partners(spec.foot_bodies)

  # Geometry.

  def hand_keypoints(self, x: torch.Tensor) -> torch.Tensor:
    """(..., 18) the two hands' keypoint triples (base frame) -> the mirrored ones."""
    from cwi.env.mdp import hand_frames_from_keypoints

    offsets = self.hand_offsets.to(x)
    points = x.reshape(*x.shape[:-1], 2, 3, 3)
    # The triples are exact rigid images of the offsets: Kabsch recovers the frames exactly.
    pos, rot = hand_frames_from_keypoints(points, offsets)
    pos, rot = self.hand_frames(pos, rot)
    return keypoints(pos, rot, offsets).reshape(x.shape)

  def upper_reference(self, x: torch.Tensor) -> torch.Tensor:
    """The teacher's reference m_u (q_u, K_u positions, 6-D orientations, keypoints, hands)."""
    k, n = len(self.key_frames.names), len(self.upper_joints.names)
    sizes = (n, 3 * k, 6 * k, 9 * k, 18)
    if x.shape[-1] != sum(sizes):
      raise ValueError(f"upper_reference: {x.shape[-1]} values, expected {sum(sizes)} ({sizes})")
    q, pos, rot6d, _, hands = torch.split(x, list(sizes), dim=-1)
    pos = pos.reshape(*pos.shape[:-1], k, 3)
    rot = rot6d_to_matrix(rot6d.reshape(*rot6d.shape[:-1], k, 6))
    pos, rot = self.key_frames(pos, rot)
    points = keypoints(pos, rot, self.key_offsets.to(x))
    flat = x.shape[:-1]
    return torch.cat(
      [
        self.upper_joints(q),
        pos.reshape(*flat, -1),
        torch.cat([rot[..., :, 0], rot[..., :, 1]], dim=-1).reshape(*flat, -1),
        points.reshape(*flat, -1),
        self.hand_keypoints(hands),
      ],
      dim=-1,
    )

  # Terms.

  def term(self, name: str) -> Mirror:
    """The mirror of observation term `name` (a term of `cwi.tasks.env_cfg`'s groups)."""

    def scale(factors: Sequence[float]) -> Mirror:
      return lambda x: x * torch.as_tensor(factors, dtype=x.dtype, device=x.device)

    def same(x: torch.Tensor) -> torch.Tensor:
      return x

    terms: dict[str, Mirror] = {
      "base_ang_vel": scale(AXIAL),
      "projected_gravity": scale(VECTOR),
      "base_lin_vel": scale(VECTOR),
      "base_com_offset": scale(VECTOR),
      "joint_pos": self.all_joints,
      "joint_vel": self.all_joints,
      "last_action": self.actions,
      # g_l = [v_x, v_y, yaw rate, height]
      "loco_command": scale((1.0, -1.0, -1.0, 1.0)),
      "upper_joint_reference": self.upper_joints,
      "hand_keypoints": self.hand_keypoints,
      "upper_reference": self.upper_reference,
      "foot_contact": lambda x: x[..., list(self.feet)],
      "base_height": same,
      "foot_friction": same,
      "base_mass_ratio": same,
    }
    if self.head_joints is not None:
      terms["head_command"] = self.head_joints
    if name not in terms:
      raise KeyError(f"no mirror for observation term '{name}'; known: {sorted(terms)}")
    return terms[name]

  def group(self, x: torch.Tensor, layout: Sequence[tuple[str, int, int]]) -> torch.Tensor:
    """(B, D) one observation group, its terms `layout` (name, size, history) in order."""
    out, offset = [], 0
    for name, size, history in layout:
      frames = x[:, offset : offset + size].reshape(len(x), history, size // history)
      out.append(self.term(name)(frames).reshape(len(x), size))
      offset += size
    if offset != x.shape[-1]:
      raise ValueError(f"the group has {x.shape[-1]} values, its terms {offset}")
    return torch.cat(out, dim=-1)


@dataclass
class EnvMirror:
  """A `TaskMirror` bound to an env's observation layout."""

  task: TaskMirror
  layouts: dict[str, list[tuple[str, int, int]]]

  def observations(self, obs: TensorDict) -> TensorDict:
    # A TensorDict iterates over its batch, not its keys. Its top-level keys are strs (typed as
    # nested keys, str | tuple[str, ...]).
    names = list(obs.keys())
    keys = [k for k in names if isinstance(k, str)]
    unknown = [k for k in keys if k not in self.layouts]
    if unknown:
      raise KeyError(f"no observation layout for {unknown}; groups: {list(self.layouts)}")
    mirrored = {k: self.task.group(obs[k], self.layouts[k]) for k in keys}
    return TensorDict(mirrored, batch_size=obs.batch_size)

  def actions(self, actions: torch.Tensor) -> torch.Tensor:
    return self.task.actions(actions)

  @staticmethod
  def of(env: Any) -> EnvMirror:
    """The mirror of a (wrapped) CWI env, built once and kept on the env."""
    base = getattr(env, "unwrapped", env)
    cached = getattr(base, "_cwi_mirror", None)
    if cached is not None:
      return cached
    from cwi.env.commands import UPPER_COMMAND

    upper = base.command_manager.get_term(UPPER_COMMAND)
    manager = base.observation_manager
    layouts = {
      group: [
        (name, _size(dim), manager.get_term_cfg(group, name).history_length or 1)
        for name, dim in zip(names, manager.group_obs_term_dim[group], strict=True)
      ]
      for group, names in manager.active_terms.items()
      if manager.group_obs_concatenate[group]
    }
    mirror = EnvMirror(
      TaskMirror(
        upper.cfg.robot,
        action_joints(base),
        upper.reference.key_keypoint_offsets,
        upper.reference.hand_keypoint_offsets,
      ),
      layouts,
    )
    base._cwi_mirror = mirror
    return mirror


def _size(dim: Sequence[int]) -> int:
  size = 1
  for d in dim:
    size *= d
  return size


def action_joints(env: Any) -> list[str]:
  """The joints the policy's actions drive, in action order: the targets of every action term
  that takes a slice of the action (terms without one, e.g. commanded PD targets, add none)."""
  manager = env.action_manager
  joints: list[str] = []
  for name in manager.active_terms:
    term = manager.get_term(name)
    if term.action_dim == 0:
      continue
    names = getattr(term, "target_names", None)
    if names is None or len(names) != term.action_dim:
      raise ValueError(f"action term '{name}' does not map its actions to named joints")
    joints.extend(names)
  return joints


def mirror_augmentation(
  env: Any, obs: TensorDict | None = None, actions: torch.Tensor | None = None
) -> tuple[TensorDict | None, torch.Tensor | None]:
  """rsl_rl's symmetry `data_augmentation_func`: [originals; mirror images] along the batch."""
  mirror = EnvMirror.of(env)
  # TensorDict.cat is torch.cat on tensordicts, typed as returning one.
  obs_out = None if obs is None else TensorDict.cat([obs, mirror.observations(obs)], dim=0)
  act_out = None if actions is None else torch.cat([actions, mirror.actions(actions)], dim=0)
  return obs_out, act_out


MIRROR_AUGMENTATION = f"{__name__}:{mirror_augmentation.__name__}"
"""`symmetry_cfg["data_augmentation_func"]` for rsl_rl (resolved by name)."""
