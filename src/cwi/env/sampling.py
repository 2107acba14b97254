"""Where each environment starts in the upper-body library: uniform over frames, or adaptive.

Adaptive sampling follows mjlab's tracking command (`MotionCommand._adaptive_sampling`) across a
library of many clips instead of one motion: the library is cut into bins of about a second per
clip; failures are counted per bin and folded into an exponential moving average once per env
step; a start bin is drawn with probability proportional to the failure average plus a uniform
share, smoothed by a kernel that leans towards the bins just before a failure (so an episode starts
a little before where it failed) without leaking into the next clip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class AdaptiveSamplingCfg:
  bin_seconds: float = 1.0
  uniform_ratio: float = 0.1
  """Share of the probability mass spread uniformly over frames (mjlab's adaptive_uniform_ratio)."""
  alpha: float = 0.001
  """EMA rate of the failure counts per env step (mjlab's adaptive_alpha)."""
  kernel_size: int = 1
  kernel_lambda: float = 0.8


class AdaptiveFrameSampler:
  """Start frames (global indices into a stacked library) for resetting environments."""

  def __init__(
    self,
    clip_offsets: torch.Tensor,
    fps: float,
    cfg: AdaptiveSamplingCfg | None = None,
    device: str | torch.device = "cpu",
  ) -> None:
    self.cfg = cfg or AdaptiveSamplingCfg()
    offsets = torch.as_tensor(clip_offsets, dtype=torch.long).cpu()
    lengths = offsets[1:] - offsets[:-1]
    if len(lengths) == 0 or torch.any(lengths <= 0):
      raise ValueError("the library needs at least one clip and no empty clips")
    per_bin = max(1, round(self.cfg.bin_seconds * fps))
    starts, sizes, last = [], [], []
    for start, length in zip(offsets[:-1].tolist(), lengths.tolist(), strict=True):
      count = math.ceil(length / per_bin)
      first = len(starts)
      for b in range(count):
        starts.append(start + b * per_bin)
        sizes.append(min(per_bin, length - b * per_bin))
        last.append(first + count - 1)
    self.device = torch.device(device)
    self.bin_start = torch.tensor(starts, device=self.device)
    self.bin_frames = torch.tensor(sizes, device=self.device)
    self.num_frames = int(offsets[-1])
    self.num_bins = len(starts)
    # Frame -> bin, for counting failures at the frames where episodes ended.
    self.frame_bin = torch.repeat_interleave(torch.arange(self.num_bins), torch.tensor(sizes)).to(
      self.device
    )
    k = max(1, self.cfg.kernel_size)
    ahead = torch.arange(self.num_bins)[:, None] + torch.arange(k)[None]
    self._kernel_index = torch.minimum(ahead, torch.tensor(last)[:, None]).to(self.device)
    kernel = torch.tensor([self.cfg.kernel_lambda**i for i in range(k)])
    self._kernel = (kernel / kernel.sum()).to(self.device)
    self.failed = torch.zeros(self.num_bins, device=self.device)
    self._current_failed = torch.zeros(self.num_bins, device=self.device)

  def probabilities(self) -> torch.Tensor:
    """(num_bins,) start-bin probabilities of the adaptive mode."""
    share = self.bin_frames.float() / self.num_frames
    raw = self.failed + self.cfg.uniform_ratio * share
    smooth = (raw[self._kernel_index] * self._kernel).sum(dim=1)
    return smooth / smooth.sum()

  def sample(
    self, count: int, adaptive: bool = True, generator: torch.Generator | None = None
  ) -> torch.Tensor:
    """(count,) start frames: uniform over all frames, or by the adaptive bin probabilities."""
    if count == 0:
      return torch.zeros(0, dtype=torch.long, device=self.device)
    if not adaptive:
      return torch.randint(0, self.num_frames, (count,), device=self.device, generator=generator)
    bins = torch.multinomial(self.probabilities(), count, replacement=True, generator=generator)
    within = torch.rand(count, device=self.device, generator=generator)
    return self.bin_start[bins] + (within * self.bin_frames[bins]).long()

  def record_failures(self, frames: torch.Tensor) -> None:
    """Count episodes that failed at these (global) frames; folded in by `step`."""
    if frames.numel():
      self._current_failed += torch.bincount(
        self.frame_bin[frames.long()], minlength=self.num_bins
      ).float()

  def step(self) -> None:
    """Once per env step: failure EMA <- alpha * this step's failures + (1 - alpha) * EMA."""
    a = self.cfg.alpha
    self.failed = a * self._current_failed + (1.0 - a) * self.failed
    self._current_failed.zero_()

  def entropy(self) -> float:
    """Normalised entropy of the adaptive distribution (1 = uniform over bins)."""
    p = self.probabilities()
    h = -(p * (p + 1e-12).log()).sum().item()
    return h / math.log(self.num_bins) if self.num_bins > 1 else 1.0
