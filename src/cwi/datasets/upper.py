"""M_u: the upper-body motion library, built from EVERY clip, expressed in the robot's base frame.

The paper keeps the whole corpus for the upper body because, once a clip is re-expressed relative
to the base, even fast spins and jumps supply clean arm trajectories (Sec. III-B). Per frame the
library stores m_u = {q_u, p_k, R_k, p~_k} for k in K_u, the two hand keypoint poses the student
is commanded with (g_u^stu), and the base's own motion for statistics:

  feature          shape       meaning (all in the base body frame unless said otherwise)
  joint_pos        (17,)       upper joint angles q_u in RobotSpec.upper_joints order (rad)
  joint_vel        (17,)       their velocities (rad/s)
  body_pos         (8, 3)      K_u link origins, roles in UPPER_KEY_ROLES order (m)
  body_rot6d       (8, 6)      K_u link orientations: first then second column of R_base^T R_link
  body_keypoints   (8, 3, 3)   three points per link, HAND_KEYPOINT_OFFSETS in the link frame (m)
  hand_keypoints   (2, 3, 3)   (left, right) hand frame sites' keypoints: the 18-D g_u^stu (m)
  base_state       (4,)        base height (m), v_x, v_y in the heading frame (m/s), yaw rate
                               (rad/s): not part of m_u, kept for the corpus report (Fig. 3)
                               and as the base part of HOVER*'s full-body reference
  lower_joint_pos  (12,)       lower joint angles in RobotSpec.lower_joints order (rad): not part
                               of m_u, the leg part of HOVER*'s full-body reference

(the K_u count is 8, q_u has 17 joints and the legs 12 for Oli; other robots get their own sizes.)

Storage: float16 for everything, 2 bytes x 212 values = 424 bytes per frame for Oli, so the paper's
scale of 7 M frames (~39 h at 50 Hz) takes 7e6 x 424 B = 2.97 GB (2.76 GiB), within 3 GB; float32
would take 5.9 GB. (Format version 1 had no `lower_joint_pos`: 400 bytes per frame; it still
opens, only HOVER*'s full-body reference needs a rebuild.) Precision: float16 has 11 significant
bits, so for |x| < 2 m the spacing is at most 2^-10 m and a rounded coordinate is off by at most
0.49 mm, a 3-D point by at most 0.85 mm. Nothing on the upper body is 2 m from the base (the arm
chain is about 1 m), and every clip is checked while it is written: a position off by 1 mm or more
after rounding (a broken clip) makes the clip fail instead of being stored. Angles with |q| < 4 rad
are off by at most 0.001 rad, 6-D rotation entries (in [-1, 1]) by at most 0.00025, velocities by
a relative 2^-12.

Layout: clips are stacked train first, then eval, each part sorted by name, so a split is one
contiguous frame range. The split is 85/15 by clip, decided by a hash of the clip name (`split_of`),
so it does not change when clips are added or the build is rerun.
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from cwi.datasets.clips import (
  MANIFEST_FILE,
  ClipError,
  ClipFile,
  base_motion,
  load_clip,
)
from cwi.datasets.library import FeatureWriter, Library, StackedClipsView, atomic_folder
from cwi.geometry import in_frame, rot6d, wxyz_to_matrix
from cwi.retarget.clip import RobotClip

if TYPE_CHECKING:
  from cwi.robots.spec import RobotSpec

UPPER_FORMAT = "cwi.upper_body_library"
UPPER_FEATURES = (
  "joint_pos",
  "joint_vel",
  "body_pos",
  "body_rot6d",
  "body_keypoints",
  "hand_keypoints",
  "base_state",
  "lower_joint_pos",
)
UPPER_VERSION = 2
"""Format version written; version 1 (no `lower_joint_pos`) is still read."""
FULL_BODY_FEATURES = ("base_state", "lower_joint_pos")
"""What a full-body (HOVER*) reference needs beyond m_u; missing from version-1 libraries."""
BASE_STATE = ("base_height", "v_x", "v_y", "yaw_rate")
POSITION_FEATURES = ("body_pos", "body_keypoints", "hand_keypoints")
STORAGE_DTYPE = np.dtype(np.float16)
POSITION_TOLERANCE_M = 1e-3
TRAIN_FRACTION = 0.85
PAPER_FRAMES = 7_000_000
SIZE_BUDGET_BYTES = 3e9

Split = Literal["train", "eval", "all"]


def split_of(name: str, train_fraction: float = TRAIN_FRACTION) -> Literal["train", "eval"]:
  """'train' or 'eval' from the first 8 bytes of sha256(name) read as a fraction of 2^64."""
  digest = hashlib.sha256(name.encode("utf-8")).digest()
  return "train" if int.from_bytes(digest[:8], "big") / 2.0**64 < train_fraction else "eval"


@dataclass(frozen=True)
class UpperLayout:
  """What the per-clip computation needs from a RobotSpec, as plain picklable data (the build
  may run in worker processes)."""

  robot: str
  base_body: str
  joints: tuple[str, ...]
  lower_joints: tuple[str, ...]
  key_roles: tuple[str, ...]
  key_bodies: tuple[str, ...]
  key_offsets: np.ndarray
  """(3, 3) keypoints of every K_u link, in the link's body frame."""
  hand_sites: tuple[str, ...]
  hand_bodies: tuple[str, ...]
  site_pos: np.ndarray
  """(2, 3) each hand site's position in its body's frame."""
  site_rot: np.ndarray
  """(2, 3, 3) each hand site's orientation in its body's frame."""
  hand_offsets: np.ndarray
  """(2, 3, 3) keypoints in each hand site's frame."""

  @staticmethod
  def from_spec(spec: RobotSpec) -> UpperLayout:
    from cwi.robots.spec import HAND_KEYPOINT_OFFSETS, UPPER_KEY_ROLES

    model = spec.compile_raw_model()
    site_pos, site_rot = [], []
    for frame in spec.hand_frames:
      site = model.site(frame.site)
      if model.body(int(site.bodyid[0])).name != frame.body:
        raise ValueError(f"robot '{spec.name}': site '{frame.site}' is not on body '{frame.body}'")
      site_pos.append(np.array(site.pos, dtype=float))
      site_rot.append(wxyz_to_matrix(np.array(site.quat, dtype=float)))
    return UpperLayout(
      robot=spec.name,
      base_body=spec.base_body,
      joints=tuple(spec.upper_joints),
      lower_joints=tuple(spec.lower_joints),
      key_roles=UPPER_KEY_ROLES,
      key_bodies=tuple(spec.upper_key_bodies[r] for r in UPPER_KEY_ROLES),
      key_offsets=np.asarray(HAND_KEYPOINT_OFFSETS, dtype=float),
      hand_sites=tuple(f.site for f in spec.hand_frames),
      hand_bodies=tuple(f.body for f in spec.hand_frames),
      site_pos=np.stack(site_pos),
      site_rot=np.stack(site_rot),
      hand_offsets=np.stack(
        [np.asarray(f.keypoint_offsets, dtype=float) for f in spec.hand_frames]
      ),
    )

  @property
  def bodies(self) -> tuple[str, ...]:
    """Every body a clip must have."""
    return (self.base_body, *self.key_bodies, *self.hand_bodies)

  def feature_shapes(self) -> dict[str, tuple[int, ...]]:
    k, h = len(self.key_bodies), len(self.hand_bodies)
    return {
      "joint_pos": (len(self.joints),),
      "joint_vel": (len(self.joints),),
      "body_pos": (k, 3),
      "body_rot6d": (k, 6),
      "body_keypoints": (k, 3, 3),
      "hand_keypoints": (h, 3, 3),
      "base_state": (len(BASE_STATE),),
      "lower_joint_pos": (len(self.lower_joints),),
    }

  def bytes_per_frame(self) -> int:
    values = sum(int(np.prod(s)) for s in self.feature_shapes().values())
    return values * STORAGE_DTYPE.itemsize


def upper_bytes_per_frame(robot: str | RobotSpec) -> int:
  """Bytes one M_u frame takes on disk for this robot (424 for Oli)."""
  return UpperLayout.from_spec(_spec(robot)).bytes_per_frame()


def upper_features(clip: RobotClip, layout: UpperLayout) -> dict[str, np.ndarray]:
  """m_u of every frame of a clip, float64, base frame (see the module docstring)."""
  b = clip.body_index(layout.base_body)
  base_rot, base_pos = clip.body_rot_w[:, b], clip.body_pos_w[:, b]
  keys = [clip.body_index(n) for n in layout.key_bodies]
  pos = in_frame(base_rot, base_pos, clip.body_pos_w[:, keys])
  rot = np.einsum("tba,tkbc->tkac", base_rot, clip.body_rot_w[:, keys])
  keypoints = pos[:, :, None, :] + np.einsum("tkab,pb->tkpa", rot, layout.key_offsets)
  hands = [clip.body_index(n) for n in layout.hand_bodies]
  hand_body_rot = clip.body_rot_w[:, hands]
  site_rot_w = hand_body_rot @ layout.site_rot
  site_pos_w = clip.body_pos_w[:, hands] + np.einsum("thab,hb->tha", hand_body_rot, layout.site_pos)
  hand_points_w = site_pos_w[:, :, None, :] + np.einsum(
    "thab,hpb->thpa", site_rot_w, layout.hand_offsets
  )
  motion = base_motion(clip, layout.base_body)
  cols = clip.joint_columns(layout.joints)
  return {
    "joint_pos": clip.joint_pos[:, cols],
    "joint_vel": clip.joint_vel[:, cols],
    "body_pos": pos,
    "body_rot6d": rot6d(rot),
    "body_keypoints": keypoints,
    "hand_keypoints": in_frame(base_rot, base_pos, hand_points_w),
    "base_state": np.stack(
      [motion.height, motion.lin_vel[:, 0], motion.lin_vel[:, 1], motion.yaw_rate], axis=-1
    ),
    "lower_joint_pos": clip.joint_pos[:, clip.joint_columns(layout.lower_joints)],
  }


def to_storage(features: dict[str, np.ndarray], where: str) -> tuple[dict[str, np.ndarray], float]:
  """Round to float16; return the arrays and the largest position error (m).

  Raises ClipError if a value overflows float16 or a position moves by 1 mm or more."""
  stored, worst = {}, 0.0
  for name, value in features.items():
    rounded = value.astype(STORAGE_DTYPE)
    if not np.all(np.isfinite(rounded)):
      raise ClipError(
        f"{where}: {name}: values beyond the float16 range (largest |x| "
        f"{np.nanmax(np.abs(value)):.3g}) or not finite"
      )
    if name in POSITION_FEATURES and value.size:
      error = float(np.linalg.norm(rounded.astype(np.float64) - value, axis=-1).max())
      if error >= POSITION_TOLERANCE_M:
        raise ClipError(
          f"{where}: {name}: float16 rounding moves a point by {error * 1000:.2f} mm (a point "
          f"{np.abs(value).max():.2f} m from the base), expected < 1 mm; is the clip broken?"
        )
      worst = max(worst, error)
    stored[name] = rounded
  return stored, worst


@dataclass(frozen=True)
class _Processed:
  clip: ClipFile
  features: dict[str, np.ndarray] | None
  fps: float = 0.0
  info: dict[str, Any] = field(default_factory=dict)
  position_error: float = 0.0
  error: str = ""


def _process(clip: ClipFile, layout: UpperLayout) -> _Processed:
  try:
    joints = (*layout.joints, *layout.lower_joints)
    loaded = load_clip(clip, layout.robot, joints, layout.bodies)
    features, error = to_storage(upper_features(loaded, layout), str(clip.path))
  except ClipError as err:
    return _Processed(clip, None, error=str(err))
  source = loaded.meta.get("source", {})
  info = {
    "name": clip.name,
    "frames": loaded.num_frames,
    "fps": loaded.fps,
    "synthetic": loaded.synthetic,
    "source": source.get("name", "") if isinstance(source, dict) else "",
  }
  return _Processed(clip, features, loaded.fps, info, error)


def _process_all(
  clips: Sequence[ClipFile], layout: UpperLayout, workers: int
) -> Iterator[_Processed]:
  work = partial(_process, layout=layout)
  if workers <= 1 or len(clips) <= 1:
    yield from map(work, clips)
    return
  with ProcessPoolExecutor(max_workers=min(workers, len(clips))) as pool:
    yield from pool.map(work, clips, chunksize=max(1, min(32, len(clips) // (4 * workers))))


@dataclass
class UpperBuildResult:
  path: Path
  num_clips: int
  num_frames: int
  bytes_per_frame: int
  failures: list[tuple[str, str]]
  manifest: dict[str, Any]


def _spec(robot: str | RobotSpec) -> RobotSpec:
  from cwi.robots import get_robot

  return get_robot(robot) if isinstance(robot, str) else robot


def build_upper_library(
  clips: Iterable[ClipFile],
  robot: str | RobotSpec,
  out: str | Path,
  workers: int = 1,
  log: Callable[[str], None] = print,
) -> UpperBuildResult:
  """Write M_u for every clip into `out` (atomically; an existing library there is replaced).

  A clip that cannot be used (unreadable, another robot, broken values) is skipped and listed in
  `failures`; if none can be used a ValueError says why."""
  spec = _spec(robot)
  layout = UpperLayout.from_spec(spec)
  clips = list(clips)
  splits = {c.name: split_of(c.name) for c in clips}
  ordered = [c for c in clips if splits[c.name] == "train"] + [
    c for c in clips if splits[c.name] == "eval"
  ]
  workers = workers or os.cpu_count() or 1
  started = time.perf_counter()
  failures: list[tuple[str, str]] = []
  entries: list[dict[str, Any]] = []
  worst_position = 0.0
  with atomic_folder(out) as tmp:
    writer = FeatureWriter(tmp, layout.feature_shapes(), STORAGE_DTYPE)
    try:
      for done in _process_all(ordered, layout, workers):
        if done.features is None:
          failures.append((str(done.clip.path), done.error))
          log(f"skipped: {done.error}")
          continue
        writer.append(done.clip.name, done.fps, done.features)
        entries.append({**done.info, "file": str(done.clip.path), "split": splits[done.clip.name]})
        worst_position = max(worst_position, done.position_error)
    except BaseException:
      writer.close()
      raise
    if not entries:
      writer.close()
      raise ValueError(f"no usable clips for M_u: all {len(ordered)} clip files failed")
    n_train = sum(e["split"] == "train" for e in entries)
    offsets = writer.offsets
    manifest = writer.finish(
      {
        "format": UPPER_FORMAT,
        "version": UPPER_VERSION,
        "robot": spec.name,
        "base_body": layout.base_body,
        "policy_dt": spec.policy_dt,
        "joint_names": list(layout.joints),
        "lower_joint_names": list(layout.lower_joints),
        "key_bodies": dict(zip(layout.key_roles, layout.key_bodies, strict=True)),
        "key_keypoint_offsets": layout.key_offsets.tolist(),
        "hand_frames": [
          {"site": s, "body": b, "keypoint_offsets": o.tolist()}
          for s, b, o in zip(
            layout.hand_sites, layout.hand_bodies, layout.hand_offsets, strict=True
          )
        ],
        "rotation": "6d: first then second column of R_base^T R_link (Zhou et al. 2019)",
        "base_state": list(BASE_STATE),
        "command_ranges": spec.command_ranges.as_dict(),
        "split": {
          "rule": "sha256(clip name)[:8] / 2^64 < train_fraction -> train",
          "train_fraction": TRAIN_FRACTION,
          "train": {"clips": [0, n_train], "frames": [0, offsets[n_train]]},
          "eval": {"clips": [n_train, len(entries)], "frames": [offsets[n_train], offsets[-1]]},
        },
        "precision": {
          "storage_dtype": STORAGE_DTYPE.name,
          "position_tolerance_m": POSITION_TOLERANCE_M,
          "max_position_error_m": worst_position,
        },
        "clips": entries,
        "failures": [{"file": f, "reason": r} for f, r in failures],
      }
    )
  frames = manifest["num_frames"]
  bpf = manifest["bytes_per_frame"]
  log(
    f"M_u: {len(entries)} clips ({n_train} train / {len(entries) - n_train} eval), {frames} "
    f"frames, {bpf} bytes/frame, {frames * bpf / 1e6:.2f} MB in {time.perf_counter() - started:.1f}"
    f" s; {PAPER_FRAMES / 1e6:.0f} M frames would take {PAPER_FRAMES * bpf / 1e9:.2f} GB; "
    f"largest float16 position error {worst_position * 1000:.3f} mm"
  )
  return UpperBuildResult(Path(out), len(entries), frames, bpf, failures, manifest)


class UpperBodyLibrary(StackedClipsView):
  """Read M_u through memory maps: nothing is loaded until indexed.

  `split` selects the clips ('train', 'eval' or 'all'); frame indices are global within the split
  (0 .. num_frames - 1) and clip indices count the split's clips."""

  def __init__(self, path: str | Path, split: Split = "train", mmap: bool = True) -> None:
    lib = Library.open(path, UPPER_FORMAT)
    if split == "all":
      c0, c1 = 0, len(lib.clip_names)
    elif split in ("train", "eval"):
      c0, c1 = lib.manifest["split"][split]["clips"]
    else:
      raise ValueError(f"split must be 'train', 'eval' or 'all', got {split!r}")
    f0, f1 = int(lib.clip_offsets[c0]), int(lib.clip_offsets[c1])
    self.path = Path(path)
    self.version = int(lib.manifest.get("version", 1))
    if self.version not in (1, UPPER_VERSION):
      raise ValueError(
        f"{self.path / MANIFEST_FILE}: version {self.version}, expected 1 or {UPPER_VERSION} "
        "(a newer version needs a newer cwi)"
      )
    self.split = split
    self.manifest = lib.manifest
    self.clip_names = lib.clip_names[c0:c1]
    self.clip_offsets = lib.clip_offsets[c0 : c1 + 1] - f0
    self.fps = lib.fps[c0:c1]
    self._index = {n: i for i, n in enumerate(self.clip_names)}
    self._data = {f: lib.load_feature(f, mmap)[f0:f1] for f in lib.manifest["features"]}

  @property
  def bytes_per_frame(self) -> int:
    return int(self.manifest["bytes_per_frame"])

  def frames(
    self, index: int | slice | np.ndarray, features: Sequence[str] | None = None
  ) -> dict[str, np.ndarray]:
    """Features of frames by global index (int, slice or integer array), as float32 copies."""
    names = features or self.features
    return {n: np.asarray(self.feature(n)[index], dtype=np.float32) for n in names}

  def clip_index(self, clip: int | str) -> int:
    if isinstance(clip, str):
      if clip not in self._index:
        raise KeyError(f"{self.path}: no clip '{clip}' in the {self.split} split")
      return self._index[clip]
    if not -self.num_clips <= clip < self.num_clips:
      raise IndexError(f"clip {clip} out of range ({self.num_clips} clips in {self.split})")
    return clip % self.num_clips

  def clip_slice(self, clip: int | str) -> slice:
    c = self.clip_index(clip)
    return slice(int(self.clip_offsets[c]), int(self.clip_offsets[c + 1]))

  def clip(self, clip: int | str, features: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """One clip's features as memory-mapped float16 views (no copy)."""
    window = self.clip_slice(clip)
    return {n: self.feature(n)[window] for n in features or self.features}

  def locate(self, index: int | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(clip index, frame within the clip) of global frame indices."""
    index = np.asarray(index)
    if np.any((index < 0) | (index >= self.num_frames)):
      raise IndexError(f"frame index out of range (0 to {self.num_frames - 1})")
    clip = np.searchsorted(self.clip_offsets, index, side="right") - 1
    return clip, index - self.clip_offsets[clip]
