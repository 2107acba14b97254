"""The robot side of retargeting: the points and frames matched to the human, on the robot's bodies.

Everything here is derived from the robot's MJCF and `RobotSpec`, at the zero pose (base at the
origin, facing +X): key bodies, the head, the hand frames, a rectangle under each sole taken
from the foot's collision geometry (so soles, not ankles, are put on the ground), and the foot's
collision geometry itself (`FootGeometry`: its true lowest point at any pose, whatever the geom
types, for the ground constraint and the penetration figure).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np

from cwi.motion.human import SIDES
from cwi.robots.kinematics import KinematicTree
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


_GEOM = mujoco.mjtGeom
LOWEST_POINT_GEOMS = (
  _GEOM.mjGEOM_SPHERE,
  _GEOM.mjGEOM_CAPSULE,
  _GEOM.mjGEOM_ELLIPSOID,
  _GEOM.mjGEOM_CYLINDER,
  _GEOM.mjGEOM_BOX,
  _GEOM.mjGEOM_MESH,
)
"""Geom types `geom_lowest_point` handles (planes and height fields are ground, not feet)."""
_UP = np.array([0.0, 0.0, 1.0])


def geom_lowest_point(
  kind: int,
  size: np.ndarray,
  pos: np.ndarray,
  rot: np.ndarray,
  vertices: np.ndarray | None = None,
) -> np.ndarray:
  """(..., 3) world point of least z on the surface of MuJoCo geoms of one type.

  `size` (..., 3) is MuJoCo's geom_size (broadcast against the poses), `pos` (..., 3) and `rot`
  (..., 3, 3) the geom's world pose, `vertices` (V, 3) a mesh's vertices in the geom frame (as
  MuJoCo stores them: mesh_vert). The point is exact for every type: sphere, the lower end of a
  capsule's segment minus the radius along world z; box, the lowest corner; cylinder, the lowest
  point of the lower end disc's rim; ellipsoid, the support point along -z; mesh, the lowest vertex
  (collisions use its convex hull, whose lowest point is a vertex).
  """
  size = np.asarray(size, dtype=float)
  axis = rot[..., :, 2]
  if kind == _GEOM.mjGEOM_SPHERE:
    return pos - size[..., :1] * _UP
  if kind in (_GEOM.mjGEOM_CAPSULE, _GEOM.mjGEOM_CYLINDER):
    radius, half = size[..., :1], size[..., 1:2]
    # The segment end (disc centre) further down; either one when the axis is horizontal.
    down = np.where(axis[..., 2:3] > 0.0, -1.0, 1.0)
    end = pos + down * half * axis
    if kind == _GEOM.mjGEOM_CAPSULE:
      return end - radius * _UP
    # The disc's lowest rim point lies along the downward direction projected onto the disc's
    # plane; a level disc is flat, its centre as low as its rim.
    across = _UP - axis[..., 2:3] * axis
    norm = np.linalg.norm(across, axis=-1, keepdims=True)
    return end - radius * across / np.maximum(norm, 1e-12) * (norm > 1e-12)
  if kind == _GEOM.mjGEOM_BOX:
    # Each half extent goes down along its axis: the sign of the axis' world z picks the corner.
    signs = np.where(rot[..., 2, :] > 0.0, -1.0, 1.0)
    return pos + np.einsum("...ij,...j->...i", rot, signs * size)
  if kind == _GEOM.mjGEOM_ELLIPSOID:
    # Surface c + R S u, |u| = 1; z = (S R^T e_z) . u is least at u = -v / |v|, v = S R^T e_z.
    v = size * rot[..., 2, :]
    u = -v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
    return pos + np.einsum("...ij,...j->...i", rot, size * u)
  if kind == _GEOM.mjGEOM_MESH:
    if vertices is None:
      raise ValueError("geom_lowest_point: a mesh geom needs its vertices (mesh_vert)")
    world = pos[..., None, :] + np.einsum("...ij,vj->...vi", rot, vertices)
    lowest = np.argmin(world[..., 2], axis=-1)
    return np.take_along_axis(world, lowest[..., None, None], axis=-2)[..., 0, :]
  raise ValueError(
    f"geom_lowest_point: geom type {kind} is not supported; supported: "
    + ", ".join(_GEOM(k).name.removeprefix("mjGEOM_").lower() for k in LOWEST_POINT_GEOMS)
  )


def collision_geoms(model: mujoco.MjModel, body: int) -> list[int]:
  """Ids of the geoms of `body` (MuJoCo body id) that collide (contype or conaffinity set)."""
  return [
    g
    for g in range(model.ngeom)
    if model.geom_bodyid[g] == body and (model.geom_contype[g] or model.geom_conaffinity[g])
  ]


class FootGeometry:
  """A body's collision geoms, posed with the body: their lowest point at any number of poses.

  Geoms of one type are evaluated together (a G1 foot is seven capsules); meshes one by one.
  """

  def __init__(self, model: mujoco.MjModel, body: int, where: str) -> None:
    geoms = collision_geoms(model, body)
    if not geoms:
      raise ValueError(f"{where}: body '{model.body(body).name}' has no collision geometry")
    self._groups: list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]] = []
    by_kind: dict[int, list[int]] = {}
    for g in geoms:
      kind = int(model.geom_type[g])
      if kind not in LOWEST_POINT_GEOMS:
        raise ValueError(
          f"{where}: geom '{model.geom(g).name}' of body '{model.body(body).name}' has type "
          f"{_GEOM(kind).name}; supported: "
          + ", ".join(_GEOM(k).name.removeprefix("mjGEOM_").lower() for k in LOWEST_POINT_GEOMS)
        )
      if kind == _GEOM.mjGEOM_MESH:
        mesh = int(model.geom_dataid[g])
        start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        vertices = np.array(model.mesh_vert[start : start + count], dtype=float)
        self._groups.append((kind, *self._local_pose(model, [g]), vertices))
      else:
        by_kind.setdefault(kind, []).append(g)
    for kind, ids in by_kind.items():
      self._groups.append((kind, *self._local_pose(model, ids), None))

  @staticmethod
  def _local_pose(model: mujoco.MjModel, ids: list[int]):
    rot = np.zeros((len(ids), 9))
    for i, g in enumerate(ids):
      mujoco.mju_quat2Mat(rot[i], model.geom_quat[g])
    return (
      model.geom_size[ids].astype(float),
      model.geom_pos[ids].astype(float),
      rot.reshape(-1, 3, 3),
    )

  def lowest_point(self, body_pos: np.ndarray, body_rot: np.ndarray) -> np.ndarray:
    """(..., 3) world point of least z over all the geoms, body pose (..., 3), (..., 3, 3)."""
    best = None
    for kind, size, pos, rot, vertices in self._groups:
      world_pos = body_pos[..., None, :] + np.einsum("...ij,gj->...gi", body_rot, pos)
      world_rot = np.einsum("...ij,gjk->...gik", body_rot, rot)
      low = geom_lowest_point(kind, size, world_pos, world_rot, vertices)
      low = np.take_along_axis(low, np.argmin(low[..., 2], axis=-1)[..., None, None], -2)[..., 0, :]
      best = low if best is None else np.where(low[..., 2:] < best[..., 2:], low, best)
    if best is None:
      raise ValueError("FootGeometry without geoms (its constructor refuses that)")
    return best


def _bottom_samples(model: mujoco.MjModel, g: int, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
  """World points of geom g that can touch a floor under it: its lowest point and, where the
  lowest part is a line or a face at some poses, the ends of that line or the face's corners."""
  kind, size = int(model.geom_type[g]), model.geom_size[g]
  if kind == _GEOM.mjGEOM_BOX:
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return pos + (signs * size) @ rot.T
  if kind == _GEOM.mjGEOM_CAPSULE:
    # Both ends' lowest points: a lying capsule touches along its whole segment.
    return np.array([pos + e * size[1] * rot[:, 2] - size[0] * _UP for e in (-1.0, 1.0)])
  if kind == _GEOM.mjGEOM_CYLINDER:
    theta = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
    rim = size[0] * np.stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)], axis=1)
    ends = [rim + np.array([0.0, 0.0, e * size[1]]) for e in (-1.0, 1.0)]
    return np.concatenate([pos + end @ rot.T for end in ends])
  if kind == _GEOM.mjGEOM_MESH:
    mesh = int(model.geom_dataid[g])
    start, count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
    return pos + model.mesh_vert[start : start + count] @ rot.T
  return geom_lowest_point(kind, size, pos, rot)[None]


@dataclass(frozen=True)
class _Point:
  body: int
  offset: np.ndarray


class RobotPoints:
  """Bodies, points and frames of one robot, in the order the retargeting solver uses them."""

  def __init__(self, spec: RobotSpec) -> None:
    self.spec = spec
    self.model = spec.compile_raw_model()
    self.kinematics = KinematicTree(self.model)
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
    self.foot_geometry = tuple(
      FootGeometry(self.model, self.model.body(b).id, f"robot '{spec.name}'")
      for b in spec.foot_bodies
    )
    """Per side, the foot's collision geoms: the true lowest point at any pose."""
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
    """The rectangle (in the foot frame) spanned by the lowest parts of the foot's collision geoms
    at the zero pose (sole flat): what is within 1 mm of the lowest point touches a flat floor."""
    m, d = self.model, self._rest_data
    body = m.body(foot_body).id
    # `FootGeometry` has checked that there are geoms, all of supported types.
    samples = [
      _bottom_samples(m, g, d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3))
      for g in collision_geoms(m, body)
    ]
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

  def lowest_foot_points(self, body_pos: np.ndarray, body_rot: np.ndarray) -> np.ndarray:
    """(..., 2, 3) lowest point of each foot's collision geometry (left, right), from body poses
    (..., bodies, 3) and (..., bodies, 3, 3) as `forward` returns them."""
    return np.stack(
      [
        geometry.lowest_point(body_pos[..., b, :], body_rot[..., b, :, :])
        for geometry, b in zip(self.foot_geometry, self.foot_bodies, strict=True)
      ],
      axis=-2,
    )

  def forward(self, root_pos: np.ndarray, root_rot: np.ndarray, q: np.ndarray):
    """Body positions and rotations (numpy, float64) for (T,) poses."""
    return self.kinematics.forward(root_pos, root_rot, q)
