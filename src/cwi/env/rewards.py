"""CWI's reward terms (paper Tab. I) as batched torch functions, and their grouping.

Every term belongs to exactly one of `REWARD_GROUPS`; each group gets its own critic. The task
terms are the paper's exponential kernels; the style term is computed by the algorithm from the
discriminator output (`amp_style_reward`). The per-term weights below are the paper's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

REWARD_GROUPS = ("loco", "upper", "style")


@dataclass(frozen=True)
class RewardTermSpec:
  name: str
  group: str
  weight: float

  def __post_init__(self) -> None:
    if self.group not in REWARD_GROUPS:
      raise ValueError(f"reward term '{self.name}': group '{self.group}' not in {REWARD_GROUPS}")


PAPER_REWARD_TERMS = (
  RewardTermSpec("lin_vel_xy", "loco", 3.0),
  RewardTermSpec("ang_vel_z", "loco", 2.5),
  RewardTermSpec("base_height", "loco", 2.5),
  RewardTermSpec("upper_dof_pos", "upper", 2.0),
  RewardTermSpec("tri_keypoint_pos", "upper", 3.0),
  RewardTermSpec("amp_style", "style", 2.0),
)

LIN_VEL_SIGMA_MPS = 1.0
"""sigma_v of exp(-|v_xy - v_xy^cmd|^2 / sigma_v^2). The paper writes the kernel without a scale,
i.e. 1 m/s: standing still under a 0.5 m/s goal keeps 0.78 of the term (mjlab's velocity task
uses 0.5 m/s, where it keeps 0.37)."""
ANG_VEL_SIGMA_RADPS = 1.0
"""sigma_w of exp(-(w_z - w_z^cmd)^2 / sigma_w^2): the paper's 1 rad/s (mjlab's: sqrt(0.5))."""
UPPER_DOF_SIGMA_RAD = 1.0
"""sigma_q (the paper gives no value): over the 17 stacked upper joints, 0.2 rad on each gives
exp(-0.68) = 0.51."""
BASE_HEIGHT_SIGMA_M = 1.0
"""sigma_h of the height kernel exp(-(h - h^cmd)^2 / sigma_h^2). The paper writes the kernel without
a scale, i.e. sigma_h = 1 m, which is almost flat over the command range: 10 cm off still gives
0.99 (see docs/env.md, "Height reward scale", for the run that chose the default)."""
TRI_KEYPOINT_SIGMA_M = 0.3 * math.sqrt(24)
"""sigma_p (the paper gives none) of exp(-|p~ - p~^ref|^2 / sigma_p^2) over the stacked keypoints
of the K_u links (8 links x 3 points): 0.3 m x sqrt(24), i.e. mjlab's tracking convention
exp(-mean squared error / 0.3^2) over the 24 points, in the paper's summed form. 0.3 m on the sum
(our first choice) is 24 times stricter: on the real CMU library, where the arms start 0.2-0.3 m
per link from the reference, it gave exp(-6.5) = 0.002, no gradient toward the reference, and with
the penalties a negative upper-group reward that favours ending episodes (docs/cpu_recipe.md,
section 2). Now 5 cm on each point gives 0.97, 0.27 m gives 0.46."""


def squared_error_kernel(error_sq: torch.Tensor, sigma: float = 1.0) -> torch.Tensor:
  """exp(-e / sigma^2) for a batch of squared errors e."""
  return torch.exp(-error_sq / sigma**2)


def lin_vel_xy_reward(
  lin_vel_xy: torch.Tensor, command_xy: torch.Tensor, sigma: float = LIN_VEL_SIGMA_MPS
) -> torch.Tensor:
  """exp(-|v_xy - v_xy^cmd|^2 / sigma_v^2); (N, 2) planar velocities in the heading frame (as g_l
  and M_l)."""
  return squared_error_kernel(torch.sum((lin_vel_xy - command_xy) ** 2, dim=-1), sigma)


def ang_vel_z_reward(
  yaw_rate: torch.Tensor, command_yaw_rate: torch.Tensor, sigma: float = ANG_VEL_SIGMA_RADPS
) -> torch.Tensor:
  """exp(-(w_z - w_z^cmd)^2 / sigma_w^2); (N,)."""
  return squared_error_kernel((yaw_rate - command_yaw_rate) ** 2, sigma)


def base_height_reward(
  height: torch.Tensor, command_height: torch.Tensor, sigma: float = BASE_HEIGHT_SIGMA_M
) -> torch.Tensor:
  """exp(-(h - h^cmd)^2 / sigma_h^2); (N,). sigma_h = 1 m is the paper's form."""
  return squared_error_kernel((height - command_height) ** 2, sigma)


def upper_dof_pos_reward(
  q: torch.Tensor, q_ref: torch.Tensor, sigma: float = UPPER_DOF_SIGMA_RAD
) -> torch.Tensor:
  """exp(-|q_u - q_u^ref|^2 / sigma_q^2); (N, 17)."""
  return squared_error_kernel(torch.sum((q - q_ref) ** 2, dim=-1), sigma)


def tri_keypoint_reward(
  keypoints: torch.Tensor, keypoints_ref: torch.Tensor, sigma: float = TRI_KEYPOINT_SIGMA_M
) -> torch.Tensor:
  """exp(-|p~ - p~^ref|^2 / sigma_p^2) over the stacked keypoints; (N, ..., 3) in the base frame."""
  diff = (keypoints - keypoints_ref).reshape(keypoints.shape[0], -1)
  return squared_error_kernel(torch.sum(diff**2, dim=-1), sigma)


def amp_style_reward(discriminator_output: torch.Tensor) -> torch.Tensor:
  """max(0, 1 - 0.25 (D - 1)^2): 1 for expert-like windows (D = 1), 0 from D <= -1."""
  return torch.clamp(1.0 - 0.25 * (discriminator_output - 1.0) ** 2, min=0.0)


def group_rewards(
  terms: dict[str, torch.Tensor], specs: tuple[RewardTermSpec, ...] = PAPER_REWARD_TERMS
) -> torch.Tensor:
  """(N, len(REWARD_GROUPS)) weighted sums per group of the given per-term rewards (N,).

  Terms missing from `terms` (e.g. the style term, which the algorithm adds) count as zero; a
  term without a spec is an error, so nothing is summed without a group."""
  known = {s.name: s for s in specs}
  unknown = sorted(set(terms) - set(known))
  if unknown:
    raise KeyError(f"reward terms without a group: {unknown}; known: {sorted(known)}")
  n = next(iter(terms.values())).shape[0]
  out = torch.zeros(n, len(REWARD_GROUPS), dtype=next(iter(terms.values())).dtype)
  for name, value in terms.items():
    spec = known[name]
    out[:, REWARD_GROUPS.index(spec.group)] += spec.weight * value
  return out
