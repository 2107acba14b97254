"""`RobotClip`: one retargeted clip, saved as an npz that mjlab's tracking task can load as it is.

Keys mjlab's `MotionLoader` reads: `fps`, `joint_pos`, `joint_vel` (T, nq; model joint order),
`body_pos_w`, `body_quat_w` (wxyz), `body_lin_vel_w`, `body_ang_vel_w` (T, B, .; every body but the
world, in model order). Ours on top: `joint_names`, `body_names`, `contact` (T, 2; left, right
flat-foot stance), `key_point_names` and `target_points` (what was matched), and two JSON strings,
`meta` (provenance) and `quality` (figures below).
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from cwi.files import write_file_atomic
from cwi.geometry import matrix_to_wxyz
from cwi.motion.human import MotionFormatError

CLIP_FORMAT_VERSION = 1
MJLAB_KEYS = (
  "fps",
  "joint_pos",
  "joint_vel",
  "body_pos_w",
  "body_quat_w",
  "body_lin_vel_w",
  "body_ang_vel_w",
)


@dataclass(frozen=True)
class RobotClip:
  fps: float
  joint_names: tuple[str, ...]
  body_names: tuple[str, ...]
  joint_pos: np.ndarray
  body_pos_w: np.ndarray
  body_rot_w: np.ndarray
  """(T, B, 3, 3) body rotation matrices (saved as wxyz quaternions)."""
  contact: np.ndarray
  key_point_names: tuple[str, ...]
  target_points: np.ndarray
  meta: dict[str, Any]
  quality: dict[str, float]

  @property
  def num_frames(self) -> int:
    return self.joint_pos.shape[0]

  def joint_vel(self) -> np.ndarray:
    return np.gradient(self.joint_pos, 1.0 / self.fps, axis=0)

  def body_lin_vel_w(self) -> np.ndarray:
    return np.gradient(self.body_pos_w, 1.0 / self.fps, axis=0)

  def body_ang_vel_w(self) -> np.ndarray:
    """World-frame angular velocity by central differences of the rotations."""
    rot = self.body_rot_w
    ahead = np.concatenate([rot[1:], rot[-1:]])
    behind = np.concatenate([rot[:1], rot[:-1]])
    steps = np.full(len(rot), 2.0)
    steps[0] = steps[-1] = 1.0
    rel = ahead @ np.swapaxes(behind, -1, -2)
    vec = Rotation.from_matrix(rel.reshape(-1, 3, 3)).as_rotvec().reshape(*rel.shape[:-2], 3)
    return vec * self.fps / steps[:, None, None]

  def arrays(self) -> dict[str, np.ndarray]:
    f32 = np.float32
    return {
      "fps": np.array(self.fps, dtype=f32),
      "joint_pos": self.joint_pos.astype(f32),
      "joint_vel": self.joint_vel().astype(f32),
      "body_pos_w": self.body_pos_w.astype(f32),
      "body_quat_w": matrix_to_wxyz(self.body_rot_w).astype(f32),
      "body_lin_vel_w": self.body_lin_vel_w().astype(f32),
      "body_ang_vel_w": self.body_ang_vel_w().astype(f32),
      "joint_names": np.array(self.joint_names),
      "body_names": np.array(self.body_names),
      "contact": self.contact.astype(bool),
      "key_point_names": np.array(self.key_point_names),
      "target_points": self.target_points.astype(f32),
      "meta": np.array(json.dumps({**self.meta, "format_version": CLIP_FORMAT_VERSION})),
      "quality": np.array(json.dumps(self.quality)),
    }

  def save(self, path: str | Path) -> Path:
    """Write atomically (a temporary file renamed over `path` when complete)."""
    arrays = self.arrays()
    for key, array in arrays.items():
      if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
        raise MotionFormatError(f"{path}: {key}: NaN or infinite values; the clip is not written")
    buffer = io.BytesIO()
    np.savez_compressed(buffer, allow_pickle=False, **arrays)  # plain arrays only
    return write_file_atomic(path, buffer.getvalue())


def load_clip_arrays(path: str | Path) -> dict[str, Any]:
  """Load and check a RobotClip npz; raise MotionFormatError naming the file and the key."""
  path = Path(path)
  try:
    with np.load(path, allow_pickle=False) as data:
      arrays = {k: data[k] for k in data.files}
  except Exception as err:
    raise MotionFormatError(f"{path}: not a readable npz ({type(err).__name__}: {err})") from err
  for key in (*MJLAB_KEYS, "joint_names", "body_names", "meta", "quality"):
    if key not in arrays:
      raise MotionFormatError(f"{path}: {key}: missing; not a cwi RobotClip")
  t = arrays["joint_pos"].shape[0]
  nq, nb = len(arrays["joint_names"]), len(arrays["body_names"])
  shapes = {
    "joint_pos": (t, nq),
    "joint_vel": (t, nq),
    "body_pos_w": (t, nb, 3),
    "body_quat_w": (t, nb, 4),
    "body_lin_vel_w": (t, nb, 3),
    "body_ang_vel_w": (t, nb, 3),
  }
  for key, shape in shapes.items():
    if arrays[key].shape != shape:
      raise MotionFormatError(f"{path}: {key}: shape {arrays[key].shape}, expected {shape}")
    if not np.all(np.isfinite(arrays[key])):
      raise MotionFormatError(f"{path}: {key}: contains NaN or infinite values")
  arrays["meta"] = json.loads(str(arrays["meta"]))
  arrays["quality"] = json.loads(str(arrays["quality"]))
  return arrays
