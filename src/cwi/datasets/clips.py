"""Finding and loading a robot's clips for the dataset builders (the clip files `cwi retarget`
writes, loaded as `cwi.retarget.clip.RobotClip`), and their base motion."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cwi.geometry import rot_z, yaw_of
from cwi.motion.human import MotionFormatError
from cwi.retarget.clip import RobotClip, load_clip_arrays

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


def load_clip(
  clip: ClipFile, robot: str, joints: Sequence[str], bodies: Sequence[str], min_frames: int = 2
) -> RobotClip:
  """Load and check a clip for `robot`: readable, made for it, with the joints and bodies needed.

  Raises ClipError naming the file and what is wrong."""
  try:
    arrays = load_clip_arrays(clip.path)
  except MotionFormatError as err:
    raise ClipError(str(err)) from err
  meta = arrays["meta"]
  made_for = meta.get("robot") if isinstance(meta, Mapping) else None
  if made_for != robot:
    raise ClipError(f"{clip.path}: meta.robot: clip is for robot '{made_for}', expected '{robot}'")
  try:
    loaded = RobotClip.from_arrays(arrays, clip.name, clip.path)
  except MotionFormatError as err:
    raise ClipError(str(err)) from err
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


def base_motion(clip: RobotClip, base_body: str) -> BaseMotion:
  b = clip.body_index(base_body)
  heading = rot_z(yaw_of(clip.body_rot_w[:, b]))
  lin_vel = np.einsum("tba,tb->ta", heading, clip.body_lin_vel_w[:, b])
  return BaseMotion(heading, lin_vel, clip.body_ang_vel_w[:, b, 2].copy(), clip.body_pos_w[:, b, 2])
