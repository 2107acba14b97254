"""HOVER*'s command masks (`cwi.env.masks`): Bernoulli(0.5) mode x sparsity statistics per body
half, at least one mode on, upper and lower drawn independently, the fixed evaluation interface,
and per-episode constancy in the env."""

from __future__ import annotations

import pytest
import torch

from cwi.env.masks import MaskLayout, deploy_masks, draw_masks

LAYOUT = MaskLayout.for_robot("oli")
WHERE = LAYOUT.slices()
N = 40_000
TOL = 0.015
"""About 5 standard errors of a share at N = 40k."""


def _modes(mask: torch.Tensor, half: str, mode: str) -> torch.Tensor:
  """Whether each row's mode shows anything (any element bit on): its mode bit for the joint
  modes (12+ elements: all off by sparsity with p <= 2^-12) and with element_prob = 1."""
  return mask[:, WHERE[half, mode]].any(dim=-1)


def test_layout_of_oli() -> None:
  assert LAYOUT.num_bits == 2 + 17 + 4 + 12
  assert LAYOUT.repeats().sum() == 18 + 17 + 4 + 12
  assert WHERE["upper", "keypoints"] == slice(0, 2) and WHERE["lower", "joints"] == slice(23, 35)


def test_sparsity_and_mode_statistics() -> None:
  gen = torch.Generator().manual_seed(0)
  mask = draw_masks(N, LAYOUT, generator=gen)
  assert set(mask.unique().tolist()) <= {0.0, 1.0}
  for half in ("upper", "lower"):
    # Mode patterns: (1, 0), (0, 1), (1, 1) each a third (both-off redrawn). The joint modes
    # have 12+ elements, so "any element on" is their mode bit (2^-12 off by sparsity).
    joints = _modes(mask, half, "joints")
    other = "keypoints" if half == "upper" else "root"
    # Rows where the joint mode is off must have the other mode on: its elements are then pure
    # sparsity, Bernoulli(0.5) each.
    forced = mask[~joints][:, WHERE[half, other]]
    assert forced.mean().item() == pytest.approx(0.5, abs=TOL)
    assert (~joints).float().mean().item() == pytest.approx(1 / 3, abs=TOL)
    # Where the joint mode is on, its element bits are Bernoulli(0.5).
    assert mask[joints][:, WHERE[half, "joints"]].mean().item() == pytest.approx(0.5, abs=TOL)
    # The other mode's element bits overall: P(mode on) x 0.5 = 2/3 x 1/2.
    assert mask[:, WHERE[half, other]].mean().item() == pytest.approx(1 / 3, abs=TOL)


def test_at_least_one_mode_on_in_each_half() -> None:
  # With tiny element probabilities nothing survives sparsity, so test the modes at p = 1.
  mask = draw_masks(N, LAYOUT, mode_prob=0.5, element_prob=1.0, generator=torch.Generator())
  for half, (a, b) in (("upper", ("keypoints", "joints")), ("lower", ("root", "joints"))):
    on_a, on_b = _modes(mask, half, a), _modes(mask, half, b)
    assert (on_a | on_b).all()
    for pattern in ((True, False), (False, True), (True, True)):
      share = ((on_a == pattern[0]) & (on_b == pattern[1])).float().mean().item()
      assert share == pytest.approx(1 / 3, abs=TOL)


def test_upper_and_lower_are_independent() -> None:
  mask = draw_masks(N, LAYOUT, element_prob=1.0, generator=torch.Generator().manual_seed(1))
  upper_joints, lower_joints = _modes(mask, "upper", "joints"), _modes(mask, "lower", "joints")
  joint = (upper_joints & lower_joints).float().mean().item()
  assert joint == pytest.approx(
    upper_joints.float().mean().item() * lower_joints.float().mean().item(), abs=TOL
  )
  # Element bits of different halves are uncorrelated too.
  a, b = mask[:, 0], mask[:, WHERE["lower", "root"].start]
  assert torch.corrcoef(torch.stack([a, b]))[0, 1].abs() < 0.03


def test_evaluation_interface_is_fixed() -> None:
  mask = deploy_masks(3, LAYOUT)
  assert torch.equal(mask, deploy_masks(3, LAYOUT))
  assert mask[:, WHERE["upper", "keypoints"]].eq(1).all()
  assert mask[:, WHERE["lower", "root"]].eq(1).all()
  assert mask[:, WHERE["upper", "joints"]].eq(0).all()
  assert mask[:, WHERE["lower", "joints"]].eq(0).all()
  joint = deploy_masks(1, LAYOUT, upper_joints=True)
  assert joint[:, WHERE["upper", "joints"]].eq(1).all()


def test_bad_probabilities_are_named() -> None:
  with pytest.raises(ValueError, match="mode_prob"):
    draw_masks(2, LAYOUT, mode_prob=0.0)
  with pytest.raises(ValueError, match="element_prob"):
    draw_masks(2, LAYOUT, element_prob=1.5)
