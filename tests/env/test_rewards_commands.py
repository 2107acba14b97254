"""Reward kernels against hand-computed values; goal sampling covers the box and the share."""

import math

import pytest
import torch

from cwi.env.commands import sample_locomotion_goals
from cwi.env.rewards import (
  BASE_HEIGHT_SIGMA_M,
  PAPER_REWARD_TERMS,
  REWARD_GROUPS,
  amp_style_reward,
  ang_vel_z_reward,
  base_height_reward,
  group_rewards,
  lin_vel_xy_reward,
  tri_keypoint_reward,
  upper_dof_pos_reward,
)
from cwi.robots import get_robot


def test_task_kernels_by_hand() -> None:
  v = torch.tensor([[0.5, 0.1], [0.0, 0.0]])
  cmd = torch.tensor([[0.2, -0.3], [0.0, 0.0]])
  # (0.3^2 + 0.4^2) = 0.25
  assert torch.allclose(lin_vel_xy_reward(v, cmd), torch.tensor([math.exp(-0.25), 1.0]))
  assert torch.isclose(
    ang_vel_z_reward(torch.tensor([1.0]), torch.tensor([0.5])), torch.tensor(math.exp(-0.25))
  )
  assert torch.isclose(
    base_height_reward(torch.tensor([0.8]), torch.tensor([0.6])), torch.tensor(math.exp(-0.04))
  )
  q = torch.zeros(1, 17)
  q_ref = torch.full((1, 17), 0.2)
  assert torch.isclose(upper_dof_pos_reward(q, q_ref), torch.tensor(math.exp(-17 * 0.04)))
  assert torch.isclose(
    upper_dof_pos_reward(q, q_ref, sigma=0.5), torch.tensor(math.exp(-17 * 0.04 / 0.25))
  )
  p = torch.zeros(1, 8, 3, 3)
  p_ref = p.clone()
  p_ref[..., 0] = 0.05
  assert torch.isclose(
    tri_keypoint_reward(p, p_ref, sigma=0.3), torch.tensor(math.exp(-24 * 0.0025 / 0.09))
  )
  # The default, 0.3 m x sqrt(24): mjlab's exp(-mean / 0.3^2) over the 24 points.
  assert torch.isclose(tri_keypoint_reward(p, p_ref), torch.tensor(math.exp(-0.0025 / 0.09)))


def test_amp_style_reward_by_hand() -> None:
  d = torch.tensor([1.0, 0.0, -1.0, -3.0, 2.0])
  assert torch.allclose(amp_style_reward(d), torch.tensor([1.0, 0.75, 0.0, 0.0, 0.75]))


def test_group_sums_follow_the_paper_table() -> None:
  terms = {
    "lin_vel_xy": torch.tensor([1.0, 0.5]),
    "ang_vel_z": torch.tensor([1.0, 0.0]),
    "upper_dof_pos": torch.tensor([0.5, 1.0]),
  }
  groups = group_rewards(terms)
  assert groups.shape == (2, len(REWARD_GROUPS))
  assert torch.allclose(groups[:, 0], torch.tensor([3.0 + 2.5, 1.5]))
  assert torch.allclose(groups[:, 1], torch.tensor([1.0, 2.0]))
  assert torch.all(groups[:, 2] == 0)
  assert {t.group for t in PAPER_REWARD_TERMS} == set(REWARD_GROUPS)
  with pytest.raises(KeyError, match="without a group"):
    group_rewards({"mystery": torch.ones(2)})


@pytest.mark.parametrize("robot", ["oli", "g1"])
def test_goal_sampling_covers_the_box_and_the_zero_share(robot: str) -> None:
  ranges = get_robot(robot).command_ranges
  gen = torch.Generator().manual_seed(0)
  goals, standing = sample_locomotion_goals(20000, ranges, 0.25, gen)
  assert abs(standing.float().mean().item() - 0.25) < 0.02
  assert torch.all(goals[standing, :3] == 0)
  moving = goals[~standing]
  for i, field in enumerate(("lin_vel_x", "lin_vel_y", "ang_vel_z", "base_height")):
    lo, hi = getattr(ranges, field)
    column = moving[:, i] if i < 3 else goals[:, i]
    assert column.min() >= lo and column.max() <= hi
    # Uniform: every tenth of the range is hit about equally often.
    counts = torch.histc(column, bins=10, min=lo, max=hi)
    assert counts.min() > 0.8 * counts.mean()
  with pytest.raises(ValueError):
    sample_locomotion_goals(4, ranges, 1.5)


def test_height_kernel_scale_is_a_named_parameter_of_the_task() -> None:
  # The paper's form exp(-(h - h_cmd)^2) is sigma_h = 1 m; the scale is a parameter of the kernel
  # and of the task's reward term, so a user (and the default) can make it sharper.
  h, cmd = torch.tensor([0.8]), torch.tensor([0.7])
  assert torch.isclose(base_height_reward(h, cmd, sigma=1.0), torch.tensor(math.exp(-0.01)))
  assert torch.isclose(base_height_reward(h, cmd, sigma=0.1), torch.tensor(math.exp(-1.0)))
  assert torch.isclose(
    base_height_reward(h, cmd), torch.tensor(math.exp(-0.01 / BASE_HEIGHT_SIGMA_M**2))
  )
  from cwi.tasks.env_cfg import make_env_cfg

  term = make_env_cfg("oli", "teacher", num_envs=1).rewards["base_height"]
  assert term.params["sigma"] == BASE_HEIGHT_SIGMA_M


def test_velocity_kernel_scales_are_named_parameters_of_the_task() -> None:
  # The paper's exp(-|v - v_cmd|^2) and exp(-(w - w_cmd)^2) are sigma = 1 (m/s, rad/s); mjlab's
  # velocity task uses 0.5 m/s and sqrt(0.5) rad/s. Both scales are parameters of the kernels and
  # of the task's reward terms.
  from cwi.env.rewards import ANG_VEL_SIGMA_RADPS, LIN_VEL_SIGMA_MPS
  from cwi.tasks.env_cfg import make_env_cfg

  v, cmd = torch.tensor([[0.5, 0.0]]), torch.tensor([[0.0, 0.0]])
  assert torch.isclose(lin_vel_xy_reward(v, cmd, sigma=0.5), torch.tensor(math.exp(-1.0)))
  assert torch.isclose(
    lin_vel_xy_reward(v, cmd), torch.tensor(math.exp(-0.25 / LIN_VEL_SIGMA_MPS**2))
  )
  w, w_cmd = torch.tensor([0.6]), torch.tensor([0.0])
  assert torch.isclose(ang_vel_z_reward(w, w_cmd, sigma=0.5), torch.tensor(math.exp(-1.44)))
  assert torch.isclose(
    ang_vel_z_reward(w, w_cmd), torch.tensor(math.exp(-0.36 / ANG_VEL_SIGMA_RADPS**2))
  )
  rewards = make_env_cfg("oli", "teacher", num_envs=1).rewards
  assert rewards["lin_vel_xy"].params["sigma"] == LIN_VEL_SIGMA_MPS
  assert rewards["ang_vel_z"].params["sigma"] == ANG_VEL_SIGMA_RADPS
