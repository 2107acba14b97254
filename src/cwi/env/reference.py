"""The upper-body reference library on the training device (docs/env.md, D10).

Only what the env reads per step is moved to the device, in float16: upper joint angles and
velocities, K_u link positions and 6-D orientations, the two hand keypoint triples. The K_u
keypoints are recomputed from the link poses (three fixed points per link), which halves what a
frame costs: 248 bytes, so an AMASS-size library (7 M frames) takes 1.7 GB of device memory.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from cwi.datasets.upper import Split, UpperBodyLibrary

DEVICE_FEATURES = ("joint_pos", "joint_vel", "body_pos", "body_rot6d", "hand_keypoints")
CHUNK_FRAMES = 1 << 20
"""Frames copied to the device at a time (a float32 staging copy of all of M_u would not fit)."""


class UpperReference:
  """M_u (one split) on `device`: per-frame lookups by global frame index, as float32."""

  def __init__(
    self, library: str | Path, split: Split = "train", device: str | torch.device = "cpu"
  ) -> None:
    lib = UpperBodyLibrary(library, split)
    self.path = Path(library)
    self.device = torch.device(device)
    self.clip_names = lib.clip_names
    self.clip_offsets = torch.as_tensor(lib.clip_offsets, dtype=torch.long, device=self.device)
    self.fps = torch.as_tensor(np.asarray(lib.fps, dtype=np.float32), device=self.device)
    self.num_frames = lib.num_frames
    self.data: dict[str, torch.Tensor] = {}
    for name in DEVICE_FEATURES:
      source = lib.feature(name)
      target = torch.empty(source.shape, dtype=torch.float16, device=self.device)
      for start in range(0, len(source), CHUNK_FRAMES):
        chunk = np.array(source[start : start + CHUNK_FRAMES])  # a writable copy of the memmap
        target[start : start + len(chunk)] = torch.from_numpy(chunk).to(self.device)
      self.data[name] = target
    offsets = np.asarray(lib.manifest["key_keypoint_offsets"], dtype=np.float32)
    links = self.data["body_pos"].shape[1]
    offsets = np.broadcast_to(offsets, (links, 3, 3)) if offsets.ndim == 2 else offsets
    self.key_keypoint_offsets = torch.as_tensor(np.ascontiguousarray(offsets), device=self.device)
    """(K, 3, 3) the three points of each K_u link in the link frame."""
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


def rot6d_to_matrix_torch(six: torch.Tensor) -> torch.Tensor:
  """6-D rotation (first two columns) to a matrix by Gram-Schmidt, as `cwi.datasets.rot6d_to_matrix`
  does in numpy for the builders (tested equal)."""
  a = torch.nn.functional.normalize(six[..., :3], dim=-1)
  b = six[..., 3:] - (a * six[..., 3:]).sum(-1, keepdim=True) * a
  b = torch.nn.functional.normalize(b, dim=-1)
  return torch.stack([a, b, torch.cross(a, b, dim=-1)], dim=-1)
