"""Rotations and frames in numpy, once for the whole package (torch code uses mjlab's math).

Conventions (ARCHITECTURE.md): quaternions are `wxyz` inside the package, Z-up world; a rotation
matrix maps frame coordinates to world coordinates (columns = the frame's axes in the world).
Every function is vectorised over leading axes unless it says otherwise.
"""

from __future__ import annotations

import numpy as np


def wxyz_to_matrix(quat: np.ndarray) -> np.ndarray:
  """(..., 4) wxyz quaternions (normalised here) to (..., 3, 3) rotation matrices."""
  q = np.asarray(quat, dtype=np.float64)
  q = q / np.linalg.norm(q, axis=-1, keepdims=True)
  w, x, y, z = np.moveaxis(q, -1, 0)
  rows = [
    [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
  ]
  return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def matrix_to_wxyz(matrices: np.ndarray) -> np.ndarray:
  """(..., 3, 3) rotation matrices to (..., 4) wxyz quaternions with w >= 0."""
  from scipy.spatial.transform import Rotation  # Here: a deploy program needs no scipy otherwise.

  m = np.asarray(matrices, dtype=np.float64)
  xyzw = Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat().reshape(*m.shape[:-2], 4)
  wxyz = np.concatenate([xyzw[..., 3:], xyzw[..., :3]], axis=-1)
  return np.where(wxyz[..., :1] < 0, -wxyz, wxyz)


def matrix_to_rotvec(matrices: np.ndarray) -> np.ndarray:
  """(..., 3, 3) rotation matrices to (..., 3) rotation vectors (axis x angle, angle in [0, pi])."""
  from scipy.spatial.transform import Rotation

  m = np.asarray(matrices, dtype=np.float64)
  return Rotation.from_matrix(m.reshape(-1, 3, 3)).as_rotvec().reshape(*m.shape[:-2], 3)


def xyzw_to_wxyz(quat: np.ndarray) -> np.ndarray:
  """(..., 4) from the (x, y, z, w) order of WebXR and scipy to ours."""
  q = np.asarray(quat, dtype=np.float64)
  return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def wxyz_to_xyzw(quat: np.ndarray) -> np.ndarray:
  q = np.asarray(quat, dtype=np.float64)
  return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def rot_x(angle: np.ndarray | float) -> np.ndarray:
  """(..., 3, 3) rotations by `angle` about +x."""
  c, s, o, z = _cos_sin(angle)
  return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def rot_y(angle: np.ndarray | float) -> np.ndarray:
  """(..., 3, 3) rotations by `angle` about +y."""
  c, s, o, z = _cos_sin(angle)
  return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def rot_z(angle: np.ndarray | float) -> np.ndarray:
  """(..., 3, 3) rotations by `angle` about +z (a heading)."""
  c, s, o, z = _cos_sin(angle)
  return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _cos_sin(angle: np.ndarray | float) -> tuple[np.ndarray, ...]:
  a = np.asarray(angle, dtype=np.float64)
  return np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)


def axis_angle_matrix(axis: np.ndarray, angle: np.ndarray | float) -> np.ndarray:
  """(..., 3, 3) rotations by `angle` (...) about the fixed unit `axis` (3,) (Rodrigues)."""
  x, y, z = np.asarray(axis, dtype=np.float64)
  k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
  a = np.asarray(angle, dtype=np.float64)[..., None, None]
  return np.eye(3) + np.sin(a) * k + (1.0 - np.cos(a)) * (k @ k)


def yaw_of(rot: np.ndarray) -> np.ndarray:
  """Heading angle of a frame: the direction of its x axis projected on the ground plane."""
  return np.arctan2(rot[..., 1, 0], rot[..., 0, 0])


def rotation_angle(rot: np.ndarray, ref: np.ndarray) -> np.ndarray:
  """Geodesic angle (rad) arccos(clip((tr(R_ref^T R) - 1) / 2, -1, 1)) over (..., 3, 3)."""
  trace = np.einsum(
    "...ij,...ij->...", np.asarray(ref, dtype=np.float64), np.asarray(rot, dtype=np.float64)
  )
  return np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0))


def rot6d(rot: np.ndarray) -> np.ndarray:
  """(..., 3, 3) -> (..., 6): the first column of R, then the second (Zhou et al. 2019)."""
  return np.concatenate([rot[..., :, 0], rot[..., :, 1]], axis=-1)


def rot6d_to_matrix(six: np.ndarray) -> np.ndarray:
  """Inverse of `rot6d` (Gram-Schmidt, so slightly non-orthogonal inputs such as float16 work)."""
  a = six[..., :3] / np.linalg.norm(six[..., :3], axis=-1, keepdims=True)
  b = six[..., 3:] - np.sum(a * six[..., 3:], axis=-1, keepdims=True) * a
  b = b / np.linalg.norm(b, axis=-1, keepdims=True)
  return np.stack([a, b, np.cross(a, b)], axis=-1)


def in_frame(rot: np.ndarray, origin: np.ndarray, points: np.ndarray) -> np.ndarray:
  """World points (T, ..., 3) in the frame (rot (T, 3, 3), origin (T, 3)): R^T (p - o)."""
  extra = points.ndim - origin.ndim
  o = origin.reshape(origin.shape[0], *([1] * extra), 3)
  r = rot.reshape(rot.shape[0], *([1] * extra), 3, 3)
  return np.einsum("...ba,...b->...a", r, points - o)
