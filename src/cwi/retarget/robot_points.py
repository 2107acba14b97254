"""The robot side of retargeting: the points and frames matched to the human, on the robot's bodies.

Everything here is derived from the robot's MJCF and `RobotSpec`, at the zero pose (base at the
origin, facing +X): key bodies, the head, the hand frames, and a rectangle under each sole taken
from the foot's collision geometry (so soles, not ankles, are put on the ground).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np
import torch

from cwi.motion.human import SIDES
from cwi.robots.kinematics import RobotKinematics
from cwi.robots.spec import RobotSpec

KEY_POINT_ROLES = (
  "pelvis",
  *(f"{s}_{p}" for s in SIDES for p in ("hip", "knee", "ankle")),
  *(f"{s}_{p}" for s in SIDES for p in ("shoulder", "elbow", "wrist", "hand")),
  "head",
)
"""Robot points matched to the canonical human joint of the same name ('hand': the hand frame)."""


def hand_rest_frame(distal: np.ndarray, side: str) -> np.ndarray:
  """Hand frame (columns: x distal, y, z back of the hand) from rest-pose geometry.

  Assumed of every rest pose (human rigs and robot zero poses alike): palms face down when the
  forearm points sideways (T/A pose) and face the body's midline otherwise (arm hanging, forearm
  forward). So the back of the hand is "up" for a sideways forearm and "outward" otherwise, made
  perpendicular to the forearm. This fixes the hand roll without per-rig tables.
  """
  x = distal / np.linalg.norm(distal)
  outward = np.array([0.0, 1.0 if side == "left" else -1.0, 0.0])
  back = np.array([0.0, 0.0, 1.0]) if abs(x @ outward) > 0.7 else outward
  back = back - x * (back @ x)
  z = back / np.linalg.norm(back)
  return np.stack([x, np.cross(z, x), z], axis=1)


@dataclass(frozen=True)
class _Point:
  body: int
  offset: np.ndarray


class RobotPoints:
  """Bodies, points and frames of one robot, in the order the retargeting solver uses them."""

  def __init__(self, spec: RobotSpec) -> None:
    self.spec = spec
    self.model = spec.compile_raw_model()
    self.kinematics = RobotKinematics(self.model, torch.float64)
    kin = self.kinematics
    data = mujoco.MjData(self.model)
    data.qpos[:] = 0.0
    data.qpos[3] = 1.0
    mujoco.mj_kinematics(self.model, data)
    self._rest_data = data

    bodies = {
      "pelvis": spec.base_body,
      **spec.lower_key_bodies,
      **{k: v for k, v in spec.upper_key_bodies.items() if not k.endswith("_hand")},
      "head": spec.head_body,
    }
    # Hips and shoulders are matched at the limb's root (the first body below the trunk): the
    # human joint centre is fixed on the pelvis/torso, while e.g. a hip-roll link moves with the
    # hip-pitch joint before it.
    for part in ("hip", "shoulder"):
      left, right = bodies[f"left_{part}"], bodies[f"right_{part}"]
      bodies[f"left_{part}"], bodies[f"right_{part}"] = self._limb_roots(left, right)
    points: dict[str, _Point] = {
      r: _Point(kin.body_index(b), np.zeros(3)) for r, b in bodies.items()
    }
    for frame in spec.hand_frames:
      site = self.model.site(frame.site)
      points[f"{frame.side}_hand"] = _Point(int(site.bodyid[0]) - 1, site.pos.copy())
    self.key_points = tuple(points[r] for r in KEY_POINT_ROLES)
    self.hand_bodies = tuple(
      kin.body_index(next(f.body for f in spec.hand_frames if f.side == s)) for s in SIDES
    )
    self.foot_bodies = tuple(kin.body_index(b) for b in spec.foot_bodies)
    self.sole_corners = tuple(self._sole_corners(b) for b in spec.foot_bodies)
    """Per side, (4, 3) heel-right, heel-left, toe-right, toe-left corners in the foot frame."""
    self.hand_alignment = tuple(self._hand_alignment(s) for s in SIDES)

  def _limb_roots(self, left: str, right: str) -> tuple[str, str]:
    """The children of the two bodies' nearest common ancestor on the way to each of them."""
    m = self.model

    def chain(name: str) -> list[int]:
      b, out = m.body(name).id, []
      while b > 0:
        out.append(b)
        b = int(m.body_parentid[b])
      return out[::-1]

    a, b = chain(left), chain(right)
    depth = next(i for i, (x, y) in enumerate(zip(a, b, strict=False)) if x != y)
    return m.body(a[depth]).name, m.body(b[depth]).name

  # Rest geometry (zero pose).

  def rest_point(self, role: str) -> np.ndarray:
    p = self.key_points[KEY_POINT_ROLES.index(role)]
    return (
      self._rest_data.xpos[p.body + 1] + self._rest_data.xmat[p.body + 1].reshape(3, 3) @ p.offset
    )

  @cached_property
  def rest_points(self) -> dict[str, np.ndarray]:
    return {r: self.rest_point(r) for r in KEY_POINT_ROLES}

  def rest_sole_height(self, side_index: int) -> float:
    """Height of the ankle key body above its sole at the zero pose."""
    foot = self.foot_bodies[side_index] + 1
    corners = (
      self._rest_data.xpos[foot]
      + self.sole_corners[side_index] @ self._rest_data.xmat[foot].reshape(3, 3).T
    )
    return float(self._rest_data.xpos[foot][2] - corners[:, 2].mean())

  def _sole_corners(self, foot_body: str) -> np.ndarray:
    m, d = self.model, self._rest_data
    body = m.body(foot_body).id
    samples = []
    for g in range(m.ngeom):
      if m.geom_bodyid[g] != body or (m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0):
        continue
      size, kind = m.geom_size[g], m.geom_type[g]
      if kind == mujoco.mjtGeom.mjGEOM_BOX:
        local = (
          np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * size
        )
      elif kind in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE):
        ends = (
          [np.zeros(3)]
          if kind == mujoco.mjtGeom.mjGEOM_SPHERE
          else [
            np.array([0, 0, -size[1]]),
            np.array([0, 0, size[1]]),
          ]
        )
        rot = d.geom_xmat[g].reshape(3, 3)
        # Lowest point of a sphere/capsule end: straight down in the world, back in geom axes.
        local = np.array([e + rot.T @ np.array([0, 0, -size[0]]) for e in ends])
      else:
        raise ValueError(
          f"robot '{self.spec.name}': foot geom '{m.geom(g).name}' has type {kind}; "
          "supported: box, sphere, capsule"
        )
      samples.append(d.geom_xpos[g] + local @ d.geom_xmat[g].reshape(3, 3).T)
    if not samples:
      raise ValueError(f"robot '{self.spec.name}': foot '{foot_body}' has no collision geometry")
    world = np.concatenate(samples)
    bottom = world[world[:, 2] < world[:, 2].min() + 1e-3]
    (x0, y0), (x1, y1) = bottom[:, :2].min(0), bottom[:, :2].max(0)
    z = world[:, 2].min()
    corners = np.array([[x0, y0, z], [x0, y1, z], [x1, y0, z], [x1, y1, z]])
    foot_rot = d.xmat[body].reshape(3, 3)
    return (corners - d.xpos[body]) @ foot_rot

  def _hand_alignment(self, side: str) -> np.ndarray:
    """Constant rotation A: hand body frame -> canonical hand frame (`hand_rest_frame`)."""
    hand = self.rest_points[f"{side}_hand"]
    distal = hand - self.rest_points[f"{side}_wrist"]
    if np.linalg.norm(distal) < 0.02:
      distal = hand - self.rest_points[f"{side}_elbow"]
    body = self.hand_bodies[SIDES.index(side)] + 1
    body_rot = self._rest_data.xmat[body].reshape(3, 3)
    return body_rot.T @ hand_rest_frame(distal, side)

  def forward(self, root_pos: np.ndarray, root_rot: np.ndarray, q: np.ndarray):
    """Body positions and rotations (numpy, float64) for (T,) poses."""
    with torch.no_grad():
      pos, rot = self.kinematics.forward(
        torch.from_numpy(root_pos), torch.from_numpy(root_rot), torch.from_numpy(q)
      )
    return pos.numpy(), rot.numpy()
