"""Finding and loading a robot's clips for the dataset builders (the clip files `cwi retarget`
writes), and their base motion."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cwi.geometry import rot_z, wxyz_to_matrix, yaw_of

CLIP_SUFFIX = ".npz"
DATASET_FILE = "dataset.json"
MANIFEST_FILE = "manifest.json"
# Files whose presence marks a folder as one we wrote, so a rebuild may replace it.
OWN_MARKERS = (DATASET_FILE, MANIFEST_FILE)


class ClipError(ValueError):
  """A clip file that cannot go into a library; the message names the file and the reason."""


@dataclass(frozen=True)
class ClipFile:
  name: str
  """Path relative to the clips folder, without `.npz`, with '/' separators (unique)."""
  path: Path


def find_clips(clips_dir: str | Path) -> list[ClipFile]:
  """Every `.npz` under `clips_dir` (walked, sorted by name); hidden files are skipped."""
  root = Path(clips_dir)
  if not root.is_dir():
    raise FileNotFoundError(f"{root}: no such folder")
  found = []
  for path in sorted(root.rglob(f"*{CLIP_SUFFIX}")):
    rel = path.relative_to(root)
    if any(part.startswith(".") for part in rel.parts):
      continue
    found.append(ClipFile(rel.with_suffix("").as_posix(), path))
  return found


def is_synthetic(meta: Mapping[str, Any]) -> bool:
  """True for clips made by cwi.motion.synthetic: meta 'format' (or the source's) is 'synthetic'."""
  source = meta.get("source")
  nested = source.get("format") if isinstance(source, Mapping) else None
  return meta.get("format") == "synthetic" or nested == "synthetic"


@dataclass(frozen=True)
class LoadedClip:
  """The arrays of one RobotClip the libraries need, in float64, checked against a robot."""

  name: str
  path: Path
  fps: float
  joint_names: tuple[str, ...]
  body_names: tuple[str, ...]
  joint_pos: np.ndarray
  """(T, nq) model joint order."""
  joint_vel: np.ndarray
  body_pos: np.ndarray
  """(T, B, 3) world positions."""
  body_rot: np.ndarray
  """(T, B, 3, 3) world rotations."""
  body_lin_vel: np.ndarray
  body_ang_vel: np.ndarray
  meta: dict[str, Any]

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

  @staticmethod
  def from_arrays(arrays: Mapping[str, Any], name: str, path: str | Path) -> LoadedClip:
    """From what `load_clip_arrays` returns (meta already parsed)."""
    f64 = np.float64
    return LoadedClip(
      name=name,
      path=Path(path),
      fps=float(arrays["fps"]),
      joint_names=tuple(str(n) for n in arrays["joint_names"]),
      body_names=tuple(str(n) for n in arrays["body_names"]),
      joint_pos=np.asarray(arrays["joint_pos"], dtype=f64),
      joint_vel=np.asarray(arrays["joint_vel"], dtype=f64),
      body_pos=np.asarray(arrays["body_pos_w"], dtype=f64),
      body_rot=wxyz_to_matrix(np.asarray(arrays["body_quat_w"], dtype=f64)),
      body_lin_vel=np.asarray(arrays["body_lin_vel_w"], dtype=f64),
      body_ang_vel=np.asarray(arrays["body_ang_vel_w"], dtype=f64),
      meta=dict(arrays["meta"]),
    )


def load_clip(
  clip: ClipFile, robot: str, joints: Sequence[str], bodies: Sequence[str], min_frames: int = 2
) -> LoadedClip:
  """Load and check a clip for `robot`: readable, made for it, with the joints and bodies needed.

  Raises ClipError naming the file and what is wrong."""
  from cwi.motion.human import MotionFormatError
  from cwi.retarget.clip import load_clip_arrays

  try:
    arrays = load_clip_arrays(clip.path)
  except MotionFormatError as err:
    raise ClipError(str(err)) from err
  meta = arrays["meta"]
  made_for = meta.get("robot") if isinstance(meta, Mapping) else None
  if made_for != robot:
    raise ClipError(f"{clip.path}: meta.robot: clip is for robot '{made_for}', expected '{robot}'")
  loaded = LoadedClip.from_arrays(arrays, clip.name, clip.path)
  missing = [j for j in joints if j not in loaded.joint_names]
  missing += [b for b in bodies if b not in loaded.body_names]
  if missing:
    raise ClipError(f"{clip.path}: joint_names/body_names: missing {', '.join(missing)}")
  if not (np.isfinite(loaded.fps) and loaded.fps > 0):
    raise ClipError(f"{clip.path}: fps: {loaded.fps}, expected a positive number")
  if loaded.num_frames < min_frames:
    raise ClipError(f"{clip.path}: {loaded.num_frames} frames, expected at least {min_frames}")
  return loaded


@dataclass(frozen=True)
class BaseMotion:
  """The base body's motion in its heading frame (yaw-only frame at the base origin)."""

  heading: np.ndarray
  """(T, 3, 3) Rz(yaw of the base)."""
  lin_vel: np.ndarray
  """(T, 3) base linear velocity in the heading frame (x forward, y left, z up)."""
  yaw_rate: np.ndarray
  """(T,) world z angular velocity (rad/s), the same in the heading frame."""
  height: np.ndarray
  """(T,) base origin height above the ground plane z = 0 (m)."""


def base_motion(clip: LoadedClip, base_body: str) -> BaseMotion:
  b = clip.body_index(base_body)
  heading = rot_z(yaw_of(clip.body_rot[:, b]))
  lin_vel = np.einsum("tba,tb->ta", heading, clip.body_lin_vel[:, b])
  return BaseMotion(heading, lin_vel, clip.body_ang_vel[:, b, 2].copy(), clip.body_pos[:, b, 2])
