"""`HumanMotion`: the one format every human-motion importer produces and retargeting consumes.

Conventions (every importer must meet them; `HumanMotion.validate` checks the shapes and values):
- metres, right-handed, Z up; the ground is not assumed to be at z = 0 (retargeting aligns it);
- joints are canonical names (`CANONICAL_PARENTS`), a subset always holding `REQUIRED_JOINTS`;
- `rotations[t, j]` (wxyz) is the global rotation of joint j relative to the rest pose: a bone
  vector `v` of the rest pose (`rest_positions`, same axes) is `R v` at frame t. So a hand frame
  defined on the rest geometry follows the hand through the clip, whatever the exporter's rest
  pose was (T, A, ...);
- `rest_positions` are in the same canonical axes with the rest pose facing +X (left = +Y).
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

SIDES = ("left", "right")

CANONICAL_PARENTS: dict[str, str | None] = {
  "pelvis": None,
  **{
    name: parent
    for side in SIDES
    for name, parent in (
      (f"{side}_hip", "pelvis"),
      (f"{side}_knee", f"{side}_hip"),
      (f"{side}_ankle", f"{side}_knee"),
      (f"{side}_toe", f"{side}_ankle"),
    )
  },
  "spine": "pelvis",
  "chest": "spine",
  "neck": "chest",
  "head": "neck",
  **{
    name: parent
    for side in SIDES
    for name, parent in (
      (f"{side}_collar", "chest"),
      (f"{side}_shoulder", f"{side}_collar"),
      (f"{side}_elbow", f"{side}_shoulder"),
      (f"{side}_wrist", f"{side}_elbow"),
      (f"{side}_hand", f"{side}_wrist"),
    )
  },
}
"""Canonical joints and their parents. `hand` is a point on the hand beyond the wrist (palm or
knuckles), `toe` the ball of the foot, `head` the head joint (top of the neck)."""

CANONICAL_JOINTS = tuple(CANONICAL_PARENTS)

HUMAN_MOTION_FORMAT = 1
"""Version of the npz layout `HumanMotion.save` writes (key `human_motion_format`)."""

REQUIRED_JOINTS = (
  "pelvis",
  "head",
  *(f"{s}_{p}" for s in SIDES for p in ("hip", "knee", "ankle", "shoulder", "elbow", "wrist")),
)
"""Joints retargeting cannot do without. Missing optional joints (toe, hand, spine, chest, neck,
collar) are skipped in the tree: a child hangs from its nearest present ancestor."""


FPS_RANGE = (1.0, 2000.0)
"""Frame rates a motion file can plausibly have. Outside it a header is damaged: a frame time of
1e-9 s (or a frame rate of 1e9) would otherwise surface as a resampling to billions of frames."""

MAX_POSITION_M = 1.0e5
"""No capture reaches 100 km from its origin; larger positions are damaged values (AMASS `trans`
of 1e200 is finite but overflows to infinity in the retargeting's squares)."""


def plausible_fps(fps: float) -> bool:
  """Whether `fps` lies in `FPS_RANGE` (a relative tolerance of 1e-9 for frame times such as
  0.0005 s that are not exact in binary)."""
  low, high = FPS_RANGE
  return bool(np.isfinite(fps) and low * (1 - 1e-9) <= fps <= high * (1 + 1e-9))


def plausible_frame_time(seconds: float) -> bool:
  return bool(seconds > 0 and plausible_fps(1.0 / seconds))


class MotionFormatError(ValueError):
  """Unusable input motion; the message names the file, the field and what was expected."""


def canonical_parents(joint_names: tuple[str, ...]) -> tuple[int, ...]:
  """Parent index of each joint within `joint_names` (nearest present canonical ancestor)."""
  index = {name: i for i, name in enumerate(joint_names)}
  parents = []
  for name in joint_names:
    parent = CANONICAL_PARENTS[name]
    while parent is not None and parent not in index:
      parent = CANONICAL_PARENTS[parent]
    parents.append(-1 if parent is None else index[parent])
  return tuple(parents)


@dataclass(frozen=True)
class HumanMotion:
  """A human motion clip in canonical form (see the module docstring for the conventions)."""

  fps: float
  joint_names: tuple[str, ...]
  positions: np.ndarray
  """(T, J, 3) global joint positions, metres, Z up."""
  rotations: np.ndarray
  """(T, J, 4) wxyz global rotation of each joint relative to the rest pose."""
  rest_positions: np.ndarray
  """(J, 3) rest-pose joint positions, metres, Z up, facing +X."""
  source: dict[str, str | float | int] = field(default_factory=dict)
  """Provenance: path, format, skeleton preset, unit scale, up axis, source fps, ..."""

  @property
  def num_frames(self) -> int:
    return self.positions.shape[0]

  @property
  def duration(self) -> float:
    return (self.num_frames - 1) / self.fps if self.num_frames else 0.0

  @property
  def parents(self) -> tuple[int, ...]:
    return canonical_parents(self.joint_names)

  @property
  def name(self) -> str:
    return str(self.source.get("name", "motion"))

  def index(self, joint: str) -> int:
    try:
      return self.joint_names.index(joint)
    except ValueError:
      raise KeyError(
        f"{self.name}: no joint '{joint}' (has {', '.join(self.joint_names)})"
      ) from None

  def has(self, joint: str) -> bool:
    return joint in self.joint_names

  def position(self, joint: str) -> np.ndarray:
    """(T, 3) positions of one joint."""
    return self.positions[:, self.index(joint)]

  def validate(self) -> HumanMotion:
    """Check shapes, names and values; raise `MotionFormatError` naming the clip and the field."""
    where = self.source.get("path", self.name)
    t, j = self.positions.shape[:2] if self.positions.ndim == 3 else (-1, -1)
    unknown = [n for n in self.joint_names if n not in CANONICAL_PARENTS]
    if unknown:
      raise MotionFormatError(f"{where}: joint_names: not canonical: {unknown}")
    missing = [n for n in REQUIRED_JOINTS if n not in self.joint_names]
    if missing:
      raise MotionFormatError(f"{where}: joint_names: required joints missing: {missing}")
    expected = {
      "positions": (self.positions, (t, len(self.joint_names), 3)),
      "rotations": (self.rotations, (t, len(self.joint_names), 4)),
      "rest_positions": (self.rest_positions, (len(self.joint_names), 3)),
    }
    for label, (array, shape) in expected.items():
      if array.shape != shape or j != len(self.joint_names):
        raise MotionFormatError(f"{where}: {label}: shape {array.shape}, expected {shape}")
      if not np.all(np.isfinite(array)):
        raise MotionFormatError(f"{where}: {label}: contains NaN or infinite values")
    largest = float(np.abs(self.positions).max(initial=0.0))
    if largest > MAX_POSITION_M:
      raise MotionFormatError(
        f"{where}: positions: values up to {largest:.3g} m, expected within {MAX_POSITION_M:g} m "
        f"of the origin (damaged translations?)"
      )
    if t < 2:
      raise MotionFormatError(f"{where}: positions: {max(t, 0)} frames, expected at least 2")
    if not plausible_fps(self.fps):
      raise MotionFormatError(
        f"{where}: fps: {self.fps:g}, expected {FPS_RANGE[0]:g} to {FPS_RANGE[1]:g} frames per "
        f"second"
      )
    return self

  def resample(self, fps: float) -> HumanMotion:
    """Resample to `fps`: positions interpolated linearly, rotations by slerp; same time span."""
    if fps <= 0:
      raise ValueError(f"fps must be positive, got {fps}")
    times = np.arange(self.num_frames) / self.fps
    new_times = np.arange(int(np.floor(self.duration * fps + 1e-9)) + 1) / fps
    positions = np.empty((len(new_times), *self.positions.shape[1:]))
    for j in range(len(self.joint_names)):
      for axis in range(3):
        positions[:, j, axis] = np.interp(new_times, times, self.positions[:, j, axis])
    rotations = np.empty((len(new_times), len(self.joint_names), 4))
    for j in range(len(self.joint_names)):
      wxyz = self.rotations[:, j]
      slerp = Slerp(times, Rotation.from_quat(wxyz[:, [1, 2, 3, 0]]))
      xyzw = slerp(new_times).as_quat()
      rotations[:, j] = xyzw[:, [3, 0, 1, 2]]
    source = {**self.source, "resampled_from_fps": self.source.get("resampled_from_fps", self.fps)}
    return replace(self, fps=float(fps), positions=positions, rotations=rotations, source=source)

  def save(self, path: str | Path) -> Path:
    """Write as npz (atomic): fps, joint_names, positions, rotations, rest_positions, source."""
    from cwi.files import write_file_atomic

    buffer = io.BytesIO()
    np.savez_compressed(
      buffer,
      human_motion_format=np.array(HUMAN_MOTION_FORMAT),
      fps=np.array(self.fps),
      joint_names=np.array(self.joint_names),
      positions=self.positions.astype(np.float32),
      rotations=self.rotations.astype(np.float32),
      rest_positions=self.rest_positions,
      source=np.array(json.dumps(self.source)),
    )
    return write_file_atomic(path, buffer.getvalue())


def read_human_motion(path: str | Path, arrays: dict[str, np.ndarray]) -> HumanMotion:
  """A `HumanMotion` from the arrays of an npz written by `HumanMotion.save`."""
  version = int(arrays["human_motion_format"])
  if version != HUMAN_MOTION_FORMAT:
    raise MotionFormatError(
      f"{path}: human_motion_format: {version}, expected {HUMAN_MOTION_FORMAT} (newer cwi?)"
    )
  for key in ("fps", "joint_names", "positions", "rotations", "rest_positions", "source"):
    if key not in arrays:
      raise MotionFormatError(f"{path}: {key}: missing")
  try:
    source = json.loads(str(arrays["source"]))
  except ValueError as err:
    raise MotionFormatError(f"{path}: source: not JSON ({err})") from None
  names = tuple(str(n) for n in arrays["joint_names"])
  return HumanMotion(
    fps=float(arrays["fps"]),
    joint_names=names,
    positions=np.asarray(arrays["positions"], dtype=np.float64),
    rotations=np.asarray(arrays["rotations"], dtype=np.float64),
    rest_positions=np.asarray(arrays["rest_positions"], dtype=np.float64),
    source={**source, "path": str(path)},
  ).validate()
