"""`RobotClip`: one robot clip, the one type for it: built by the retargeter (velocities computed
from the positions) or loaded from its file (`RobotClip.load`: float64, the stored velocities, its
name and path), saved as an npz that mjlab's tracking task can load as it is.

Keys mjlab's `MotionLoader` reads: `fps`, `joint_pos`, `joint_vel` (T, nq; model joint order),
`body_pos_w`, `body_quat_w` (wxyz), `body_lin_vel_w`, `body_ang_vel_w` (T, B, .; every body but the
world, in model order). Ours on top: `joint_names`, `body_names`, `contact` (T, 2; left, right
flat-foot stance), `key_point_names` and `target_points` (what was matched), and two JSON strings,
`meta` (provenance) and `quality` (figures below).
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from cwi.files import write_file_atomic
from cwi.geometry import matrix_to_wxyz, wxyz_to_matrix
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


def is_synthetic(meta: Mapping[str, Any]) -> bool:
  """True for clips made by cwi.motion.synthetic: meta 'format' (or the source's) is 'synthetic'."""
  source = meta.get("source")
  nested = source.get("format") if isinstance(source, Mapping) else None
  return meta.get("format") == "synthetic" or nested == "synthetic"


@dataclass(frozen=True)
class RobotClip:
  """One robot clip. Built by the retargeter, its velocities are computed from the positions;
  loaded (`load`, `from_arrays`), it holds the file's arrays in float64 with the stored velocities
  (`stored_*`), its name and path. `joint_vel`, `body_lin_vel_w` and `body_ang_vel_w` give either.
  """

  fps: float
  joint_names: tuple[str, ...]
  body_names: tuple[str, ...]
  joint_pos: np.ndarray
  """(T, nq) model joint order."""
  body_pos_w: np.ndarray
  """(T, B, 3) world positions."""
  body_rot_w: np.ndarray
  """(T, B, 3, 3) body rotation matrices (saved as wxyz quaternions)."""
  contact: np.ndarray
  key_point_names: tuple[str, ...]
  target_points: np.ndarray
  meta: dict[str, Any]
  quality: dict[str, float]
  stored_joint_vel: np.ndarray | None = None
  """The velocities the clip's file holds (a loaded clip); None: computed from the positions."""
  stored_body_lin_vel_w: np.ndarray | None = None
  stored_body_ang_vel_w: np.ndarray | None = None
  name: str = ""
  """A loaded clip's name (for the datasets: its path under the clips folder, without `.npz`)."""
  path: Path | None = None
  """The file a loaded clip was read from."""

  @property
  def num_frames(self) -> int:
    return self.joint_pos.shape[0]

  @property
  def synthetic(self) -> bool:
    return is_synthetic(self.meta)

  def joint_columns(self, names: Sequence[str]) -> np.ndarray:
    index = {n: i for i, n in enumerate(self.joint_names)}
    return np.array([index[n] for n in names], dtype=np.int64)

  def body_index(self, name: str) -> int:
    return self.body_names.index(name)

  @property
  def joint_vel(self) -> np.ndarray:
    if self.stored_joint_vel is not None:
      return self.stored_joint_vel
    return np.gradient(self.joint_pos, 1.0 / self.fps, axis=0)

  @property
  def body_lin_vel_w(self) -> np.ndarray:
    if self.stored_body_lin_vel_w is not None:
      return self.stored_body_lin_vel_w
    return np.gradient(self.body_pos_w, 1.0 / self.fps, axis=0)

  @property
  def body_ang_vel_w(self) -> np.ndarray:
    """World-frame angular velocity (stored, or by central differences of the rotations)."""
    if self.stored_body_ang_vel_w is not None:
      return self.stored_body_ang_vel_w
    rot = self.body_rot_w
    ahead = np.concatenate([rot[1:], rot[-1:]])
    behind = np.concatenate([rot[:1], rot[:-1]])
    steps = np.full(len(rot), 2.0)
    steps[0] = steps[-1] = 1.0
    rel = ahead @ np.swapaxes(behind, -1, -2)
    vec = Rotation.from_matrix(rel.reshape(-1, 3, 3)).as_rotvec().reshape(*rel.shape[:-2], 3)
    return vec * self.fps / steps[:, None, None]

  @staticmethod
  def load(path: str | Path, name: str | None = None) -> RobotClip:
    """Read and check a clip file (`load_clip_arrays`); `name` defaults to the file's stem.

    Raises MotionFormatError naming the file and the key."""
    path = Path(path)
    return RobotClip.from_arrays(load_clip_arrays(path), path.stem if name is None else name, path)

  @staticmethod
  def from_arrays(arrays: Mapping[str, Any], name: str, path: str | Path) -> RobotClip:
    """From what `load_clip_arrays` returns (meta parsed), in float64, with the stored velocities.

    Raises MotionFormatError for a missing or misshapen `contact`, `key_point_names` or
    `target_points`, and for `meta` / `quality` that are not JSON objects."""
    path = Path(path)
    for key in ("contact", "key_point_names", "target_points"):
      if key not in arrays:
        raise MotionFormatError(f"{path}: {key}: missing; not a cwi RobotClip")
    for key in ("meta", "quality"):
      if not isinstance(arrays[key], Mapping):
        raise MotionFormatError(f"{path}: {key}: not a JSON object")
    t = arrays["joint_pos"].shape[0]
    key_point_names = tuple(str(n) for n in arrays["key_point_names"])
    shapes = {"contact": (t, 2), "target_points": (t, len(key_point_names), 3)}
    for key, shape in shapes.items():
      if arrays[key].shape != shape:
        raise MotionFormatError(f"{path}: {key}: shape {arrays[key].shape}, expected {shape}")
    f64 = np.float64
    return RobotClip(
      fps=float(arrays["fps"]),
      joint_names=tuple(str(n) for n in arrays["joint_names"]),
      body_names=tuple(str(n) for n in arrays["body_names"]),
      joint_pos=np.asarray(arrays["joint_pos"], dtype=f64),
      body_pos_w=np.asarray(arrays["body_pos_w"], dtype=f64),
      body_rot_w=wxyz_to_matrix(np.asarray(arrays["body_quat_w"], dtype=f64)),
      contact=np.asarray(arrays["contact"], dtype=bool),
      key_point_names=key_point_names,
      target_points=np.asarray(arrays["target_points"], dtype=f64),
      meta=dict(arrays["meta"]),
      quality=dict(arrays["quality"]),
      stored_joint_vel=np.asarray(arrays["joint_vel"], dtype=f64),
      stored_body_lin_vel_w=np.asarray(arrays["body_lin_vel_w"], dtype=f64),
      stored_body_ang_vel_w=np.asarray(arrays["body_ang_vel_w"], dtype=f64),
      name=name,
      path=path,
    )

  def arrays(self) -> dict[str, np.ndarray]:
    f32 = np.float32
    return {
      "fps": np.array(self.fps, dtype=f32),
      "joint_pos": self.joint_pos.astype(f32),
      "joint_vel": self.joint_vel.astype(f32),
      "body_pos_w": self.body_pos_w.astype(f32),
      "body_quat_w": matrix_to_wxyz(self.body_rot_w).astype(f32),
      "body_lin_vel_w": self.body_lin_vel_w.astype(f32),
      "body_ang_vel_w": self.body_ang_vel_w.astype(f32),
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
    # Uncompressed: deflate shrank float64 clips by only 13 % (CMU 13_29: 4.25 -> 3.68 MB) and
    # took 0.16 s of its 1.6 s retargeting, 50 times the plain write (np.load reads both).
    np.savez(buffer, allow_pickle=False, **arrays)  # plain arrays only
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
