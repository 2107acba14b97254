"""Multi-critic advantages (paper Sec. III-C, Eq. 6): one GAE per reward group, normalised per
group, then summed with weights.

Tensors carry the reward groups in the last axis G (`cwi.env.rewards.REWARD_GROUPS`). The recursion
and the time-out bootstrap are rsl_rl's (`PPO.process_env_step`, `PPO.compute_returns`) applied to
every group column at once, so G = 1 reproduces rsl_rl exactly.

Single-critic ablation: sum the reward columns before GAE (`single_critic_rewards`) and run the same
functions with G = 1 and one value head; no per-group normalisation or weights are involved then.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch


def bootstrap_time_outs(
  rewards: torch.Tensor, values: torch.Tensor, time_outs: torch.Tensor, gamma: float
) -> torch.Tensor:
  """(N, G) r + gamma * V * time_out per group: rsl_rl's bootstrap of envs cut by a time limit.

  `values` are the critics' V(o_t) of the same step (rsl_rl's convention); `time_outs` (N,) is
  bool or 0/1. Returns a new tensor."""
  _check(rewards.shape == values.shape, f"rewards {rewards.shape} != values {values.shape}")
  _check(time_outs.shape == rewards.shape[:1], f"time_outs {time_outs.shape}: expected (N,)")
  return rewards + gamma * values * time_outs.to(values.dtype).unsqueeze(-1)


def group_gae(
  rewards: torch.Tensor,
  values: torch.Tensor,
  dones: torch.Tensor,
  last_values: torch.Tensor,
  gamma: float,
  lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
  """(advantages, returns), both (T, N, G): GAE(gamma, lam) per group, rsl_rl's recursion.

  rewards, values (T, N, G); dones (T, N) or (T, N, 1), bool or 0/1 (terminal after step t, time
  outs included: bootstrap those in the rewards first); last_values (N, G) = V(o_T)."""
  _check(rewards.ndim == 3, f"rewards {rewards.shape}: expected (T, N, G)")
  _check(rewards.shape == values.shape, f"rewards {rewards.shape} != values {values.shape}")
  num_steps, num_envs, _ = rewards.shape
  _check(
    dones.shape in ((num_steps, num_envs), (num_steps, num_envs, 1)),
    f"dones {dones.shape}: expected (T, N) or (T, N, 1)",
  )
  _check(last_values.shape == values.shape[1:], f"last_values {last_values.shape}: expected (N, G)")
  not_terminal = 1.0 - dones.reshape(num_steps, num_envs, 1).to(values.dtype)
  returns = torch.empty_like(values)
  advantage = torch.zeros_like(last_values)
  for step in reversed(range(num_steps)):
    next_values = last_values if step == num_steps - 1 else values[step + 1]
    delta = rewards[step] + not_terminal[step] * gamma * next_values - values[step]
    advantage = delta + not_terminal[step] * gamma * lam * advantage
    returns[step] = advantage + values[step]
  # rsl_rl derives the advantages back from the returns; doing the same keeps G = 1 bit-identical.
  return returns - values, returns


def normalize_per_group(advantages: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
  """(..., G) (A_i - mean_i) / (std_i + eps) per group column over all leading axes (the batch).

  std is unbiased (torch.std), as rsl_rl normalises its single advantage."""
  _check(advantages.ndim >= 1, "advantages must have a group axis")
  flat = advantages.reshape(-1, advantages.shape[-1])
  _check(flat.shape[0] > 1, "normalising needs a batch of at least 2")
  normalized = (flat - flat.mean(dim=0)) / (flat.std(dim=0) + eps)
  return normalized.reshape(advantages.shape)


def combine_advantages(
  normalized: torch.Tensor, weights: torch.Tensor | Sequence[float]
) -> torch.Tensor:
  """(...,) sum_i w_i A_i over the group axis of (..., G) normalised advantages; weights (G,)."""
  w = torch.as_tensor(weights, dtype=normalized.dtype, device=normalized.device)
  _check(w.shape == normalized.shape[-1:], f"weights {tuple(w.shape)}: expected (G,)")
  return (normalized * w).sum(dim=-1)


def single_critic_rewards(rewards: torch.Tensor) -> torch.Tensor:
  """(..., 1) the group columns summed: the single-critic ablation's reward (GAE with G = 1)."""
  return rewards.sum(dim=-1, keepdim=True)


def _check(ok: bool, message: str) -> None:
  if not ok:
    raise ValueError(message)
