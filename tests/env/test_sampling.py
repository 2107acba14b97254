"""Start-frame sampling over a multi-clip library: coverage, adaptivity, clip boundaries."""

import torch

from cwi.env.sampling import AdaptiveFrameSampler, AdaptiveSamplingCfg

OFFSETS = torch.tensor([0, 120, 145, 400])  # clips of 120, 25 and 255 frames at 50 fps


def test_bins_follow_the_clips() -> None:
  s = AdaptiveFrameSampler(OFFSETS, fps=50.0)
  # 120 -> 50+50+20, 25 -> 25, 255 -> 5 x 50 + 5.
  assert s.bin_frames.tolist() == [50, 50, 20, 25, 50, 50, 50, 50, 50, 5]
  assert s.bin_start.tolist() == [0, 50, 100, 120, 145, 195, 245, 295, 345, 395]
  assert s.frame_bin[119].item() == 2 and s.frame_bin[120].item() == 3


def test_uniform_and_fresh_adaptive_are_uniform_over_frames() -> None:
  s = AdaptiveFrameSampler(OFFSETS, fps=50.0)
  gen = torch.Generator().manual_seed(0)
  for adaptive in (False, True):
    frames = s.sample(200_000, adaptive=adaptive, generator=gen)
    assert frames.min() >= 0 and frames.max() < 400
    share = torch.bincount(frames, minlength=400).float() / len(frames)
    assert torch.allclose(share, torch.full((400,), 1 / 400), atol=1.5e-3)
  assert abs(s.entropy() - 0.97) < 0.03  # bins differ in size, so not exactly 1


def test_failures_draw_starts_to_their_bin() -> None:
  s = AdaptiveFrameSampler(OFFSETS, fps=50.0, cfg=AdaptiveSamplingCfg(alpha=0.5))
  for _ in range(5):
    s.record_failures(torch.tensor([300, 310, 320]))
    s.step()
  p = s.probabilities()
  assert p.argmax().item() == 7 and p[7] > 0.8
  frames = s.sample(10_000, generator=torch.Generator().manual_seed(1))
  assert ((frames >= 295) & (frames < 345)).float().mean() > 0.8
  # The average decays without new failures.
  before = s.failed[7].item()
  s.step()
  assert s.failed[7].item() == 0.5 * before


def test_kernel_leans_back_but_not_across_clips() -> None:
  cfg = AdaptiveSamplingCfg(alpha=1.0, uniform_ratio=0.0, kernel_size=3, kernel_lambda=0.5)
  s = AdaptiveFrameSampler(OFFSETS, fps=50.0, cfg=cfg)
  s.record_failures(torch.tensor([150]))  # bin 4, first bin of the third clip
  s.step()
  p = s.probabilities()
  assert p[4] > 0 and p[3] == 0 and p[2] == 0, p  # nothing leaks into the clips before
  s = AdaptiveFrameSampler(OFFSETS, fps=50.0, cfg=cfg)
  s.record_failures(torch.tensor([250]))  # bin 6
  s.step()
  p = s.probabilities()
  assert p[6] > p[5] > p[4] > 0 and p[7] == 0  # leans towards the bins just before


def test_zero_requests_give_empty_results() -> None:
  s = AdaptiveFrameSampler(OFFSETS, fps=50.0)
  assert s.sample(0).shape == (0,) and s.sample(0, adaptive=False).shape == (0,)
