"""Per-group rewards (docs/env.md, D5): each reward term belongs to one of `REWARD_GROUPS`, and the
env reports, next to mjlab's scalar reward, its split over the groups (one critic per group).

`GroupedRewardManager` only reads what mjlab's `RewardManager.compute` already computed, so the
scalar reward and the training signal of plain mjlab are unchanged; `CwiRlEnv` swaps it in and
exposes the split as `extras["reward_groups"]` (N, 3). The style column stays zero here: the
algorithm writes the AMP reward into it (D7: as `weight x r_style x step_dt`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
from mjlab.envs import ManagerBasedRlEnv, types
from mjlab.envs.manager_based_rl_env import ManagerBasedRlEnvCfg
from mjlab.managers.reward_manager import RewardManager, RewardTermCfg

from cwi.env.amp import AMP_GROUP, AMP_TERM, AmpWindow
from cwi.env.rewards import REWARD_GROUPS

AMP_TERMINAL = "amp_terminal"
"""extras key: (n_done, window * D) the AMP windows of the envs reset in this step, as ended."""
AMP_TERMINAL_IDS = "amp_terminal_ids"
"""extras key: (n_done,) the env ids of those rows."""


@dataclass(kw_only=True)
class GroupedRewardTermCfg(RewardTermCfg):
  """A reward term and the group whose critic it trains (paper Sec. III-C: each regulariser goes
  with the group it mainly shapes). Every term of a CWI task is one; a baseline declares its own
  terms' groups where it adds them."""

  group: str

  def __post_init__(self) -> None:
    if self.group not in REWARD_GROUPS:
      raise ValueError(f"reward term group '{self.group}' is not one of {REWARD_GROUPS}")


ENV_GROUPS = tuple(g for g in REWARD_GROUPS if g != "style")
"""The groups the env fills; style is the algorithm's."""


def term_groups(terms: Mapping[str, RewardTermCfg]) -> dict[str, str]:
  """The group of each reward term, as its `GroupedRewardTermCfg` declares it.

  A term without a group raises a KeyError naming it: silently dropping it would make the group
  columns no longer sum to the scalar reward."""
  groups: dict[str, str] = {}
  for name, cfg in terms.items():
    group = getattr(cfg, "group", None)
    if group is None:
      raise KeyError(
        f"reward term '{name}' has no group: declare it with cwi.env.grouped."
        f"GroupedRewardTermCfg(..., group=one of {REWARD_GROUPS})"
      )
    groups[name] = group
  return groups


def group_matrix(manager: RewardManager, device: str | torch.device) -> torch.Tensor:
  """(n_terms, len(REWARD_GROUPS)) 0/1: active term i of `manager` sums into its group's column."""
  names = list(manager.active_terms)
  groups = term_groups({name: manager.get_term_cfg(name) for name in names})
  matrix = torch.zeros(len(names), len(REWARD_GROUPS), dtype=torch.float, device=device)
  for i, name in enumerate(names):
    matrix[i, REWARD_GROUPS.index(groups[name])] = 1.0
  return matrix


def group_rewards_of(manager: RewardManager, matrix: torch.Tensor, dt: float) -> torch.Tensor:
  """(N, len(REWARD_GROUPS)) the last computed step of a plain mjlab `RewardManager`, split by
  `matrix` (from `group_matrix`), dt-scaled as mjlab's `scale_rewards_by_dt=True` does: what
  `GroupedRewardManager` reports, for envs built without `CwiRlEnv` (mjlab's own train/play)."""
  return manager._step_reward @ matrix * dt


class GroupedRewardManager(RewardManager):
  """mjlab's reward manager plus `group_reward` (N, len(REWARD_GROUPS)): per group, the sum of its
  terms' weighted (and, as configured, dt-scaled) step values, so `group_reward.sum(-1)` equals
  the scalar reward up to float rounding."""

  def __init__(
    self,
    cfg: dict[str, RewardTermCfg],
    env: ManagerBasedRlEnv,
    *,
    scale_by_dt: bool = True,
  ) -> None:
    super().__init__(cfg, env, scale_by_dt=scale_by_dt)
    # Kept here rather than read back from mjlab's private `_scale_by_dt`.
    self.scale_by_dt = scale_by_dt
    self.reward_group_names: tuple[str, ...] = REWARD_GROUPS
    self.group_matrix = group_matrix(self, self.device)
    self.group_reward = torch.zeros(
      self.num_envs, len(REWARD_GROUPS), dtype=torch.float, device=self.device
    )
    self._group_episode_sums = torch.zeros_like(self.group_reward)

  def compute(self, dt: float) -> torch.Tensor:
    reward = super().compute(dt)
    # mjlab stores each term's step value (weight x value, NaN/Inf already zeroed; 0 for weight-0
    # terms) unscaled in `_step_reward` and adds it x scale to the scalar reward; scaling it back
    # gives the same contributions, so the columns sum to `reward` (to ~1 ulp per term).
    scale = dt if self.scale_by_dt else 1.0
    torch.matmul(self._step_reward, self.group_matrix, out=self.group_reward)
    self.group_reward *= scale
    self._group_episode_sums += self.group_reward
    return reward

  def reset(self, env_ids: torch.Tensor | slice | None = None) -> dict[str, torch.Tensor]:
    extras = super().reset(env_ids)
    if env_ids is None:
      env_ids = slice(None)
    # Same normalisation as mjlab's `Episode_Reward/*`: episode sum per second of max episode.
    means = self._group_episode_sums[env_ids].mean(dim=0) / self._env.max_episode_length_s
    for g in ENV_GROUPS:
      extras[f"Episode_RewardGroup/{g}"] = means[REWARD_GROUPS.index(g)]
    self._group_episode_sums[env_ids] = 0.0
    return extras


class CwiRlEnv(ManagerBasedRlEnv):
  """`ManagerBasedRlEnv` with `GroupedRewardManager`; every `step` puts the group split of the
  returned reward in `extras["reward_groups"]` (N, len(REWARD_GROUPS)), and, when envs were
  reset, their terminal AMP windows in `extras[AMP_TERMINAL]` / `extras[AMP_TERMINAL_IDS]`. Like
  the returned reward, the group split is the manager's buffer, overwritten by the next step:
  copy it to keep it."""

  reward_manager: GroupedRewardManager

  def __init__(self, cfg: ManagerBasedRlEnvCfg, device: str, **kwargs: Any) -> None:
    super().__init__(cfg, device, **kwargs)
    self.reward_group_names: tuple[str, ...] = REWARD_GROUPS
    self.extras["reward_groups"] = self.reward_manager.group_reward

  def load_managers(self) -> None:
    super().load_managers()
    # mjlab builds its RewardManager inline in `load_managers`, so it is replaced afterwards. Its
    # construction only resolves the terms (no sim state), so building a second one is harmless
    # (class-based terms would be instantiated twice; the teacher has none); the visualizers are
    # set up after this returns and pick up ours.
    self.reward_manager = GroupedRewardManager(
      self.cfg.rewards, self, scale_by_dt=self.cfg.scale_rewards_by_dt
    )

  def step(self, action: torch.Tensor) -> types.VecEnvStepReturn:
    self.extras.pop(AMP_TERMINAL, None)
    self.extras.pop(AMP_TERMINAL_IDS, None)
    out = super().step(action)
    self.extras["reward_groups"] = self.reward_manager.group_reward
    return out

  def _reset_idx(self, env_ids: torch.Tensor | None = None) -> None:
    # The observation after an auto-reset holds the new episode's AMP window; the discriminator
    # and the style reward of the last transition need the window the episode ended with.
    if env_ids is not None and AMP_GROUP in self.observation_manager.active_terms:
      term: AmpWindow = self.observation_manager.get_term_cfg(AMP_GROUP, AMP_TERM).func
      self.extras[AMP_TERMINAL] = term.terminal_window(env_ids)
      self.extras[AMP_TERMINAL_IDS] = env_ids.clone()
    super()._reset_idx(env_ids)
