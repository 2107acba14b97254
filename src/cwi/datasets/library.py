"""Writing a motion library folder: stacked per-feature arrays, clip offsets and a manifest, written
atomically (`atomic_folder`), and reading one back (`Library`, `StackedClipsView`)."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cwi.datasets.clips import MANIFEST_FILE, OWN_MARKERS
from cwi.files import chmod_like_umask, write_json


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
