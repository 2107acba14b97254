"""The upper-body reference library on the training device (docs/env.md, D10).

Only what the env reads per step is moved to the device, in float16: upper joint angles and
velocities, K_u link positions and 6-D orientations, the two hand keypoint triples. The K_u
keypoints are recomputed from the link poses (three fixed points per link), which halves what a
frame costs: 248 bytes, so an AMASS-size library (7 M frames) takes 1.7 GB of device memory.
A full-body reference (`full_body`, HOVER*) also moves the base state and the lower joint angles:
280 bytes per frame, 1.96 GB for 7 M frames.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from cwi.datasets.upper import FULL_BODY_FEATURES, Split, UpperBodyLibrary

DEVICE_FEATURES = ("joint_pos", "joint_vel", "body_pos", "body_rot6d", "hand_keypoints")
CHUNK_FRAMES = 1 << 20
"""Frames copied to the device at a time (a float32 staging copy of all of M_u would not fit)."""


class UpperReference:
  """M_u (one split) on `device`: per-frame lookups by global frame index, as float32."""

  def __init__(
    self,
    library: str | Path,
    split: Split = "train",
    device: str | torch.device = "cpu",
    full_body: bool = False,
  ) -> None:
    """`full_body` also loads `FULL_BODY_FEATURES` (base state, lower joints: HOVER*)."""
    lib = UpperBodyLibrary(library, split)
    missing = [f for f in FULL_BODY_FEATURES if full_body and f not in lib.features]
    if missing:
      raise ValueError(
        f"{library}: M_u (format version {lib.version}) has no {missing}, which a full-body "
        "reference needs; rebuild the dataset with this cwi (`cwi dataset build`; the synthetic "
        "one rebuilds itself)"
      )
    self.path = Path(library)
    self.device = torch.device(device)
    self.clip_names = lib.clip_names
    self.clip_offsets = torch.as_tensor(lib.clip_offsets, dtype=torch.long, device=self.device)
    self.fps = torch.as_tensor(np.asarray(lib.fps, dtype=np.float32), device=self.device)
    self.num_frames = lib.num_frames
    self.data: dict[str, torch.Tensor] = {}
    first = int(lib.manifest["split"][split]["frames"][0]) if split != "all" else 0
    for name in DEVICE_FEATURES + (FULL_BODY_FEATURES if full_body else ()):
      shape = lib.feature(name).shape
      target = torch.empty(shape, dtype=torch.float16, device=self.device)
      for start, chunk in _read_rows(self.path / f"{name}.npy", first, first + shape[0]):
        target[start - first : start - first + len(chunk)] = torch.from_numpy(chunk).to(self.device)
      self.data[name] = target
    offsets = np.asarray(lib.manifest["key_keypoint_offsets"], dtype=np.float32)
    links = self.data["body_pos"].shape[1]
    offsets = np.broadcast_to(offsets, (links, 3, 3)) if offsets.ndim == 2 else offsets
    self.key_keypoint_offsets = torch.as_tensor(np.ascontiguousarray(offsets), device=self.device)
    """(K, 3, 3) the three points of each K_u link in the link frame."""
    hands = lib.manifest["hand_frames"]
    self.hand_sites: tuple[str, ...] = tuple(h["site"] for h in hands)
    self.hand_keypoint_offsets = torch.as_tensor(
      np.asarray([h["keypoint_offsets"] for h in hands], dtype=np.float32), device=self.device
    )
    """(2, 3, 3) the three points of each hand keypoint triple in its site's frame."""
    # Clip end (exclusive) of every frame, for advancing references without crossing clips.
    lengths = self.clip_offsets[1:] - self.clip_offsets[:-1]
    self.clip_end = torch.repeat_interleave(self.clip_offsets[1:], lengths)

  @property
  def bytes_per_frame(self) -> int:
    return sum(t[0].numel() * t.element_size() for t in self.data.values())

  def frames(self, index: torch.Tensor) -> dict[str, torch.Tensor]:
    """Features of frames `index` (any shape) as float32, plus the recomputed K_u keypoints."""
    out = {name: t[index].float() for name, t in self.data.items()}
    rot = rot6d_to_matrix_torch(out["body_rot6d"])
    out["body_rot"] = rot
    out["body_keypoints"] = out["body_pos"][..., None, :] + torch.einsum(
      "...kij,kpj->...kpi", rot, self.key_keypoint_offsets
    )
    return out

  def advance(self, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The next frame of each index and whether its clip has ended (then the caller resamples)."""
    nxt = index + 1
    ended = nxt >= self.clip_end[index]
    return torch.where(ended, index, nxt), ended


def _read_rows(path: Path, start: int, stop: int):
  """Rows [start, stop) of an .npy file in chunks, read with plain file reads: a memory map would
  leave the whole file resident in this process (it counts towards its memory) while it is read."""
  with open(path, "rb") as f:
    version = np.lib.format.read_magic(f)
    read_header = {
      (1, 0): np.lib.format.read_array_header_1_0,
      (2, 0): np.lib.format.read_array_header_2_0,
    }.get(version)
    if read_header is None:
      raise ValueError(f"{path}: .npy format version {version} is not supported")
    shape, fortran, dtype = read_header(f)
    if fortran:
      raise ValueError(f"{path}: Fortran-ordered arrays are not supported")
    row_bytes = int(np.prod(shape[1:], dtype=np.int64)) * dtype.itemsize
    header = f.tell()
    for first in range(start, stop, CHUNK_FRAMES):
      rows = min(CHUNK_FRAMES, stop - first)
      f.seek(header + first * row_bytes)
      chunk = np.empty((rows, *shape[1:]), dtype=dtype)
      if f.readinto(chunk.data.cast("B")) != rows * row_bytes:
        raise ValueError(f"{path}: truncated: fewer than {stop} rows")
      yield first, chunk


def rot6d_to_matrix_torch(six: torch.Tensor) -> torch.Tensor:
  """6-D rotation (first two columns) to a matrix by Gram-Schmidt, as `cwi.geometry.rot6d_to_matrix`
  does in numpy for the builders (tested equal)."""
  a = torch.nn.functional.normalize(six[..., :3], dim=-1)
  b = six[..., 3:] - (a * six[..., 3:]).sum(-1, keepdim=True) * a
  b = torch.nn.functional.normalize(b, dim=-1)
  return torch.stack([a, b, torch.cross(a, b, dim=-1)], dim=-1)
