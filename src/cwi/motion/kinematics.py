"""Forward kinematics of a joint tree given per-frame local rotations and translations (numpy)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def chain_forward_kinematics(
  parents: tuple[int, ...] | list[int], translations: np.ndarray, local_rotations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
  """Global positions (T, J, 3) and rotation matrices (T, J, 3, 3) of a tree.

  `parents[j] < j` (parents first, -1 for the root); `translations` (T, J, 3) or (J, 3) is each
  joint's offset from its parent in the parent's frame (the root's is its global position);
  `local_rotations` (T, J, 3, 3) rotates each joint relative to its parent.
  """
  t, j = local_rotations.shape[:2]
  translations = np.broadcast_to(translations, (t, j, 3))
  rot = np.empty_like(local_rotations)
  pos = np.empty((t, j, 3))
  for i, parent in enumerate(parents):
    if parent < 0:
      rot[:, i] = local_rotations[:, i]
      pos[:, i] = translations[:, i]
    else:
      if parent >= i:
        raise ValueError(f"joint {i}: parent {parent} must come before it")
      rot[:, i] = rot[:, parent] @ local_rotations[:, i]
      pos[:, i] = pos[:, parent] + np.einsum("tab,tb->ta", rot[:, parent], translations[:, i])
  return pos, rot


def wxyz_to_matrix(quat: np.ndarray) -> np.ndarray:
  """(..., 4) wxyz quaternions (normalised here) to (..., 3, 3) rotation matrices."""
  q = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
  w, x, y, z = np.moveaxis(q, -1, 0)
  rows = [
    [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
  ]
  return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def matrices_to_wxyz(matrices: np.ndarray) -> np.ndarray:
  """(..., 3, 3) rotation matrices to (..., 4) wxyz quaternions with w >= 0."""
  xyzw = Rotation.from_matrix(matrices.reshape(-1, 3, 3)).as_quat().reshape(*matrices.shape[:-2], 4)
  wxyz = np.concatenate([xyzw[..., 3:], xyzw[..., :3]], axis=-1)
  return np.where(wxyz[..., :1] < 0, -wxyz, wxyz)
