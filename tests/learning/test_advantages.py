"""Multi-critic advantages vs independent references: GAE by its definition (a discounted sum of TD
errors up to the episode end), rsl_rl's single-critic recursion, and hand-computed values."""

from __future__ import annotations

import pytest
import torch

from cwi.learning.advantages import (
  bootstrap_time_outs,
  combine_advantages,
  group_gae,
  normalize_per_group,
  single_critic_rewards,
)

GAMMA, LAM = 0.97, 0.9


def random_rollout(t: int, n: int, g: int, seed: int = 0):
  gen = torch.Generator().manual_seed(seed)
  rewards = torch.randn(t, n, g, generator=gen, dtype=torch.float64)
  values = torch.randn(t, n, g, generator=gen, dtype=torch.float64)
  dones = torch.rand(t, n, generator=gen) < 0.2
  dones[-1, 0] = True  # an episode ending at the last step: no bootstrap from last_values there
  dones[-1, 1] = False
  last_values = torch.randn(n, g, generator=gen, dtype=torch.float64)
  return rewards, values, dones, last_values


def gae_by_definition(rewards, values, dones, last_values, gamma, lam):
  """A_t = sum_l (gamma lam)^l delta_{t+l}, stopping after the step that ends the episode; per env
  and group, in Python floats."""
  t_len, n_envs, n_groups = rewards.shape
  adv = torch.zeros_like(rewards)
  for n in range(n_envs):
    for g in range(n_groups):
      deltas = []
      for t in range(t_len):
        next_v = float(last_values[n, g]) if t == t_len - 1 else float(values[t + 1, n, g])
        alive = 0.0 if bool(dones[t, n]) else 1.0
        deltas.append(float(rewards[t, n, g]) + gamma * alive * next_v - float(values[t, n, g]))
      for t in range(t_len):
        total, factor = 0.0, 1.0
        for k in range(t, t_len):
          total += factor * deltas[k]
          if bool(dones[k, n]):
            break
          factor *= gamma * lam
        adv[t, n, g] = total
  return adv


def rsl_rl_compute_returns(rewards, values, dones, last_values, gamma, lam):
  """The loop of rsl_rl 5.4 `PPO.compute_returns` on its (T, N, 1) storage tensors."""
  returns = torch.zeros_like(values)
  advantage = 0
  num_transitions = rewards.shape[0]
  for step in reversed(range(num_transitions)):
    next_values = last_values if step == num_transitions - 1 else values[step + 1]
    next_is_not_terminal = 1.0 - dones[step].float()
    delta = rewards[step] + next_is_not_terminal * gamma * next_values - values[step]
    advantage = delta + next_is_not_terminal * gamma * lam * advantage
    returns[step] = advantage + values[step]
  return returns - values, returns


def test_group_gae_matches_the_definition_per_env_and_group():
  rewards, values, dones, last_values = random_rollout(t=7, n=5, g=3)
  adv, ret = group_gae(rewards, values, dones, last_values, GAMMA, LAM)
  expected = gae_by_definition(rewards, values, dones, last_values, GAMMA, LAM)
  assert adv.shape == ret.shape == (7, 5, 3)
  torch.testing.assert_close(adv, expected)
  torch.testing.assert_close(ret, expected + values)


def test_group_gae_with_one_group_is_rsl_rl():
  rewards, values, dones, last_values = random_rollout(t=9, n=6, g=1, seed=1)
  rewards, values, last_values = rewards.float(), values.float(), last_values.float()
  adv, ret = group_gae(rewards, values, dones, last_values, GAMMA, LAM)
  ref_adv, ref_ret = rsl_rl_compute_returns(
    rewards, values, dones.unsqueeze(-1), last_values, GAMMA, LAM
  )
  assert torch.equal(ret, ref_ret)
  assert torch.equal(adv, ref_adv)
  # rsl_rl's storage shape (T, N, 1) for dones is accepted as well.
  adv3, _ = group_gae(rewards, values, dones.unsqueeze(-1).float(), last_values, GAMMA, LAM)
  assert torch.equal(adv3, adv)


def test_group_gae_groups_are_independent():
  rewards, values, dones, last_values = random_rollout(t=6, n=4, g=3, seed=2)
  adv, _ = group_gae(rewards, values, dones, last_values, GAMMA, LAM)
  for g in range(3):
    col, _ = group_gae(
      rewards[..., g : g + 1], values[..., g : g + 1], dones, last_values[:, g : g + 1], GAMMA, LAM
    )
    torch.testing.assert_close(adv[..., g : g + 1], col)


def test_group_gae_rejects_bad_shapes():
  rewards, values, dones, last_values = random_rollout(t=3, n=2, g=2)
  with pytest.raises(ValueError, match="dones"):
    group_gae(rewards, values, dones[:, :1], last_values, GAMMA, LAM)
  with pytest.raises(ValueError, match="last_values"):
    group_gae(rewards, values, dones, last_values[:, :1], GAMMA, LAM)


def test_bootstrap_time_outs_by_hand():
  rewards = torch.tensor([[1.0, 2.0, 0.0], [0.5, -1.0, 0.25]])
  values = torch.tensor([[10.0, 20.0, 30.0], [4.0, 8.0, 2.0]])
  time_outs = torch.tensor([False, True])
  out = bootstrap_time_outs(rewards, values, time_outs, gamma=0.5)
  expected = torch.tensor([[1.0, 2.0, 0.0], [0.5 + 2.0, -1.0 + 4.0, 0.25 + 1.0]])
  torch.testing.assert_close(out, expected)
  torch.testing.assert_close(bootstrap_time_outs(rewards, values, time_outs.float(), 0.5), expected)
  assert torch.equal(rewards[1], torch.tensor([0.5, -1.0, 0.25]))  # pure: inputs untouched


def test_bootstrap_time_outs_with_one_group_is_rsl_rl():
  gen = torch.Generator().manual_seed(3)
  rewards, values = torch.randn(8, generator=gen), torch.randn(8, 1, generator=gen)
  time_outs = (torch.rand(8, generator=gen) < 0.5).float()
  # rsl_rl 5.4 PPO.process_env_step
  expected = rewards + 0.99 * torch.squeeze(values * time_outs.unsqueeze(1), 1)
  out = bootstrap_time_outs(rewards[:, None], values, time_outs, 0.99)
  torch.testing.assert_close(out[:, 0], expected)


def test_normalize_per_group():
  gen = torch.Generator().manual_seed(4)
  adv = torch.randn(64, 3, generator=gen, dtype=torch.float64) * torch.tensor(
    [0.01, 1.0, 50.0], dtype=torch.float64
  ) + torch.tensor([3.0, -2.0, 100.0], dtype=torch.float64)
  out = normalize_per_group(adv)
  torch.testing.assert_close(out.mean(dim=0), torch.zeros(3, dtype=torch.float64))
  torch.testing.assert_close(out.std(dim=0), torch.ones(3, dtype=torch.float64), atol=1e-6, rtol=0)
  for g in range(3):
    col = adv[:, g]
    torch.testing.assert_close(out[:, g], (col - col.mean()) / (col.std() + 1e-8))
  # Leading axes are one batch: (T, N, G) equals its (T*N, G) flattening.
  torch.testing.assert_close(
    normalize_per_group(adv.reshape(8, 8, 3)).reshape(64, 3), out, rtol=0, atol=0
  )


def test_combine_advantages_by_hand():
  normalized = torch.tensor([[1.0, 2.0, 3.0], [-1.0, 0.0, 0.5]])
  out = combine_advantages(normalized, [0.5, 1.0, 2.0])
  torch.testing.assert_close(out, torch.tensor([0.5 + 2.0 + 6.0, -0.5 + 0.0 + 1.0]))
  with pytest.raises(ValueError, match="weights"):
    combine_advantages(normalized, [1.0, 1.0])


def test_single_critic_rewards_sum_the_groups():
  rewards = torch.tensor([[[1.0, 2.0, 3.0]], [[0.0, -1.0, 0.5]]])
  out = single_critic_rewards(rewards)
  assert out.shape == (2, 1, 1)
  torch.testing.assert_close(out[:, 0, 0], torch.tensor([6.0, -0.5]))
