"""Per-group rewards (D5): every term has a group, and on the teacher env the group columns split
the scalar reward exactly as mjlab's RewardManager weighted and dt-scaled the terms."""

from __future__ import annotations

import pytest
import torch

from cwi.env.grouped import CwiRlEnv, GroupedRewardManager, term_groups
from cwi.env.rewards import REWARD_GROUPS

NUM_ENVS = 4  # the shared teacher env's
STEPS = 20


@pytest.fixture(scope="module")
def env(oli_teacher_env):
  return oli_teacher_env


def test_each_term_declares_its_group_and_an_ungrouped_term_is_named() -> None:
  """The group lives with the term's cfg (a baseline declares its own where it adds it)."""
  from mjlab.managers.reward_manager import RewardTermCfg

  from cwi.env.grouped import GroupedRewardTermCfg
  from cwi.tasks.env_cfg import make_env_cfg

  rewards = make_env_cfg("oli", "teacher", num_envs=1).rewards
  groups = term_groups(rewards)
  assert groups["lin_vel_xy"] == "loco" and groups["tri_keypoint_pos"] == "upper"
  assert groups["action_rate_upper"] == "upper" and groups["flat_orientation"] == "loco"
  assert set(groups.values()) == {"loco", "upper"}  # style is the discriminators'
  plain = RewardTermCfg(func=lambda env: 0.0, weight=1.0)
  with pytest.raises(KeyError, match="'foot_slip' has no group"):
    term_groups({**rewards, "foot_slip": plain})
  with pytest.raises(ValueError, match="'feet' is not one of"):
    GroupedRewardTermCfg(func=lambda env: 0.0, weight=1.0, group="feet")


def test_group_columns_split_the_scalar_reward(env: CwiRlEnv) -> None:
  manager = env.reward_manager
  assert isinstance(manager, GroupedRewardManager)
  upper, style = REWARD_GROUPS.index("upper"), REWARD_GROUPS.index("style")
  env.reset()
  torch.manual_seed(0)
  upper_positive = False
  for _ in range(STEPS):
    action = torch.rand(NUM_ENVS, env.action_manager.total_action_dim) * 2.0 - 1.0
    _, reward, _, _, extras = env.step(action)
    groups = extras["reward_groups"]
    assert groups.shape == (NUM_ENVS, len(REWARD_GROUPS)) == (4, 3)
    assert torch.allclose(groups.sum(dim=-1), reward, atol=1e-6)
    assert (groups[:, style] == 0.0).all()
    upper_positive |= bool((groups[:, upper] > 0.0).any())
    # The split relies on mjlab's private `_step_reward` holding every term's weight x value,
    # unscaled by dt (read only in GroupedRewardManager).
    assert torch.allclose(manager._step_reward.sum(dim=-1) * env.step_dt, reward, atol=1e-6)
  assert upper_positive
  _, extras = env.reset()
  for group in ("loco", "upper"):
    assert torch.isfinite(extras["log"][f"Episode_RewardGroup/{group}"])
