"""Forward kinematics of a joint tree given per-frame local rotations and translations (numpy)."""

from __future__ import annotations

import numpy as np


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
