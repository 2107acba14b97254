"""Decoupled motion libraries for CWI: M_u (upper body, every clip, base frame) and M_l (lower body,
curated walking and squatting clips, heading frame), their statistics report, and `build_dataset`
(what `cwi dataset build` runs).

Modules: `upper` (M_u, `UpperBodyLibrary`), `lower` (M_l manifests, `LowerBodyLibrary`, candidate
proposals), `report` (the paper's Fig. 3 picture and counts). This file holds what they share:
finding and loading clips for a robot, frame math, the feature writer and atomic folder writes.

A built dataset folder:

    DIR/dataset.json         robot, clips folder, what was built, which clip files failed and why
    DIR/upper/               M_u (see cwi.datasets.upper)
    DIR/lower/walk/          M_l walking library (only with --walk)
    DIR/lower/squat/         M_l squatting library (only with --squat)
    DIR/report.png|json|txt  corpus distribution vs the command box, counts and durations

Every library folder has the same layout: one `.npy` per feature with all clips stacked along the
first axis, `clip_offsets.npy` (C+1,) int64 (clip c is frames [offsets[c], offsets[c+1])),
`clip_names.npy` (C,) str, `fps.npy` (C,) float32 and `manifest.json`.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cwi.files import chmod_like_umask, write_json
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


# ----------------------------------------------------------------------------------------------
# Clips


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


# ----------------------------------------------------------------------------------------------
# Writing libraries


@contextmanager
def atomic_folder(out: str | Path) -> Iterator[Path]:
  """Yield an empty temporary folder next to `out`; on success it replaces `out` in one rename.

  On an error the temporary folder is removed and `out` is left as it was. An existing `out` is
  replaced only if it is empty or was written by us (has a dataset.json or manifest.json), so a
  typo in --out cannot wipe an unrelated folder."""
  out = Path(out)
  if out.exists() and not _replaceable(out):
    raise ValueError(
      f"{out}: exists and is not a cwi dataset or library folder; choose another output"
    )
  out.parent.mkdir(parents=True, exist_ok=True)
  tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
  try:
    yield tmp
    chmod_like_umask(tmp, 0o777)  # mkdtemp makes it private; the result should not be.
    if out.exists():
      old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".old"))
      os.replace(out, old / "previous")
      os.replace(tmp, out)
      shutil.rmtree(old, ignore_errors=True)
    else:
      os.replace(tmp, out)
  except BaseException:
    shutil.rmtree(tmp, ignore_errors=True)
    raise


def _replaceable(folder: Path) -> bool:
  if not folder.is_dir():
    return False
  return not any(folder.iterdir()) or any((folder / m).is_file() for m in OWN_MARKERS)


class FeatureWriter:
  """Append clips feature by feature to raw files, then turn them into `.npy` files.

  Appending keeps memory to one clip whatever the corpus size; the final pass copies each raw
  file into a preallocated `.npy` (np.lib.format.open_memmap) once the frame count is known."""

  def __init__(self, folder: Path, shapes: Mapping[str, tuple[int, ...]], dtype: np.dtype) -> None:
    self.folder = folder
    self.shapes = dict(shapes)
    self.dtype = np.dtype(dtype)
    self.raw_dir = folder / ".raw"
    self.raw_dir.mkdir(parents=True)
    self._files = {name: open(self.raw_dir / f"{name}.bin", "wb") for name in shapes}  # noqa: SIM115
    self.names: list[str] = []
    self.fps: list[float] = []
    self.offsets: list[int] = [0]

  def append(self, name: str, fps: float, features: Mapping[str, np.ndarray]) -> None:
    frames = {len(features[f]) for f in self.shapes}
    if len(frames) != 1:
      raise ValueError(f"{name}: features disagree on the frame count: {sorted(frames)}")
    for feature, shape in self.shapes.items():
      array = np.ascontiguousarray(features[feature], dtype=self.dtype)
      if array.shape[1:] != shape:
        raise ValueError(f"{name}: {feature}: shape {array.shape[1:]}, expected {shape}")
      self._files[feature].write(array.tobytes())
    self.names.append(name)
    self.fps.append(float(fps))
    self.offsets.append(self.offsets[-1] + frames.pop())

  def finish(self, manifest: dict[str, Any]) -> dict[str, Any]:
    """Write the `.npy` files, clip index and manifest.json; return the manifest written."""
    total = self.offsets[-1]
    chunk_frames = 1 << 16
    for feature, shape in self.shapes.items():
      self._files[feature].close()
      raw = self.raw_dir / f"{feature}.bin"
      out = np.lib.format.open_memmap(
        self.folder / f"{feature}.npy", mode="w+", dtype=self.dtype, shape=(total, *shape)
      )
      per_frame = int(np.prod(shape))
      with open(raw, "rb") as f:
        for start in range(0, total, chunk_frames):
          count = min(chunk_frames, total - start)
          block = np.fromfile(f, dtype=self.dtype, count=count * per_frame)
          out[start : start + count] = block.reshape(count, *shape)
      out.flush()
      del out
      raw.unlink()
    self.raw_dir.rmdir()
    np.save(self.folder / "clip_offsets.npy", np.asarray(self.offsets, dtype=np.int64))
    np.save(self.folder / "clip_names.npy", np.asarray(self.names, dtype=str))
    np.save(self.folder / "fps.npy", np.asarray(self.fps, dtype=np.float32))
    full = {
      **manifest,
      "num_clips": len(self.names),
      "num_frames": int(total),
      "features": {f: {"shape": list(s), "dtype": self.dtype.name} for f, s in self.shapes.items()},
      "bytes_per_frame": self.bytes_per_frame,
    }
    write_json(self.folder / MANIFEST_FILE, full)
    return full

  @property
  def bytes_per_frame(self) -> int:
    return int(sum(np.prod(s) for s in self.shapes.values()) * self.dtype.itemsize)

  def close(self) -> None:
    for f in self._files.values():
      f.close()


@dataclass(frozen=True)
class Library:
  """What every library folder holds besides its features: the clip index and the manifest."""

  path: Path
  manifest: dict[str, Any]
  clip_names: tuple[str, ...]
  clip_offsets: np.ndarray
  fps: np.ndarray

  @staticmethod
  def open(path: str | Path, expected_format: str) -> Library:
    path = Path(path)
    manifest_path = path / MANIFEST_FILE
    if not manifest_path.is_file():
      raise FileNotFoundError(f"{path}: no {MANIFEST_FILE}; not a cwi library folder")
    manifest = json.loads(manifest_path.read_text())
    if manifest.get("format") != expected_format:
      raise ValueError(
        f"{manifest_path}: format '{manifest.get('format')}', expected '{expected_format}'"
      )
    return Library(
      path=path,
      manifest=manifest,
      clip_names=tuple(str(n) for n in np.load(path / "clip_names.npy")),
      clip_offsets=np.load(path / "clip_offsets.npy"),
      fps=np.load(path / "fps.npy"),
    )

  def load_feature(self, name: str, mmap: bool = True) -> np.ndarray:
    if name not in self.manifest["features"]:
      raise KeyError(
        f"{self.path}: no feature '{name}'; features: {list(self.manifest['features'])}"
      )
    return np.load(self.path / f"{name}.npy", mmap_mode="r" if mmap else None)


class StackedClipsView:
  """What M_u and M_l readers share: features stacked over clips (`_data`), the clip index."""

  path: Path
  clip_names: tuple[str, ...]
  clip_offsets: np.ndarray
  _data: dict[str, np.ndarray]

  @property
  def features(self) -> tuple[str, ...]:
    return tuple(self._data)

  @property
  def num_frames(self) -> int:
    return int(self.clip_offsets[-1])

  @property
  def num_clips(self) -> int:
    return len(self.clip_names)

  def __len__(self) -> int:
    return self.num_frames

  def feature(self, name: str) -> np.ndarray:
    """The stored array of one feature for all frames (memory-mapped unless loaded)."""
    if name not in self._data:
      raise KeyError(f"{self.path}: no feature '{name}'; features: {list(self._data)}")
    return self._data[name]


# ----------------------------------------------------------------------------------------------
# The whole build


@dataclass
class DatasetBuildResult:
  path: Path
  failures: list[tuple[str, str]]
  """(clip file, reason) of every clip file that was skipped."""
  summary: dict[str, Any]


def build_dataset(
  clips_dir: str | Path,
  robot: str,
  out: str | Path,
  walk: str | Path | None = None,
  squat: str | Path | None = None,
  workers: int = 1,
  log: Callable[[str], None] = print,
) -> DatasetBuildResult:
  """M_u from every clip in `clips_dir`, M_l from the walk/squat manifests, and the report.

  Manifests are checked first (clip names, frame ranges), so a typo fails before the long M_u
  pass. A clip file that cannot be used is listed in the result and skipped. Everything is
  written into a temporary folder that replaces `out` only when all of it is done."""
  from cwi.datasets.lower import build_lower_library, plan_lower_library
  from cwi.datasets.report import write_report
  from cwi.datasets.upper import build_upper_library
  from cwi.robots import get_robot

  spec = get_robot(robot)
  clips = find_clips(clips_dir)
  if not clips:
    raise FileNotFoundError(f"{clips_dir}: no {CLIP_SUFFIX} clip files")
  plans = {
    kind: plan_lower_library(manifest, clips, spec, kind)
    for kind, manifest in (("walk", walk), ("squat", squat))
    if manifest is not None
  }
  with atomic_folder(out) as tmp:
    upper = build_upper_library(clips, spec, tmp / "upper", workers=workers, log=log)
    lower = {
      kind: build_lower_library(plan, spec, tmp / "lower" / kind, log=log)
      for kind, plan in plans.items()
    }
    summary = {
      "format": "cwi.dataset",
      "robot": spec.name,
      "clips_dir": str(Path(clips_dir).resolve()),
      "clip_files": len(clips),
      "libraries": {
        "upper": "upper",
        **{kind: f"lower/{kind}" for kind in lower},
      },
      "manifests": {
        kind: str(Path(m).resolve()) for kind, m in (("walk", walk), ("squat", squat)) if m
      },
      "failures": [{"file": f, "reason": r} for f, r in upper.failures],
    }
    write_json(tmp / DATASET_FILE, summary)
    write_report(tmp, label=str(Path(out).resolve()), log=log)
  return DatasetBuildResult(Path(out), list(upper.failures), summary)
