"""Multi-critic PPO with the AMP style reward and, for the student, annealed action-matching BC
(paper Sec. III-C and III-D), as an rsl_rl algorithm class: mjlab's runner builds it from
`class_name = "cwi.learning.mc_ppo:MultiCriticPPO"` (no fork of rsl_rl).

Per env step the env reports the reward split over the groups (`extras["reward_groups"]`, loco /
upper / style, already x step_dt); the style column is filled here from the active discriminator,
as `style_weight x r_style x step_dt` (the env's dt convention, docs/env.md D7). One critic head
per group that carries a reward (no style head without a discriminator), group-wise GAE with
per-group time-out bootstrapping, per-group advantage normalisation in each mini-batch,
A = sum_i w_i A_i in the clipped surrogate, one (clipped) value loss per head.
`single_critic=True` sums the groups before GAE (the "w/o MC" ablation) with the same code.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
import torch.nn as nn
from rsl_rl.algorithms import PPO
from rsl_rl.env import VecEnv
from rsl_rl.models import MLPModel
from tensordict import TensorDict

from cwi.learning.advantages import (
  bootstrap_time_outs,
  combine_advantages,
  group_gae,
  normalize_per_group,
)
from cwi.learning.bc import bc_loss
from cwi.learning.build import build_multi_critic_ppo
from cwi.learning.config import AMP_COND_OBS, AMP_OBS, STYLE_GROUP, CwiLearnerCfg
from cwi.learning.distributed import broadcast_module
from cwi.learning.storage import GroupedRolloutStorage, required

VALUE_HEADS_KEY = "cwi_value_heads"
"""Checkpoint key: the groups of the critic's value heads, in order (["sum"] for one critic)."""


def clipped_surrogate(advantages: torch.Tensor, ratio: torch.Tensor, clip: float) -> torch.Tensor:
  """PPO's clipped surrogate loss, mean over the batch."""
  return torch.max(
    -advantages * ratio, -advantages * torch.clamp(ratio, 1.0 - clip, 1.0 + clip)
  ).mean()


class MultiCriticPPO(PPO):
  """rsl_rl's PPO with one value head per reward group, an AMP style reward and optional BC.

  `critic` outputs one value per head (len(reward_groups), or 1 in single-critic mode). `amp`
  (a `cwi.learning.discriminator.AmpStyle`, or None for "w/o AMP") scores and records the policy's
  windows and trains its discriminators after each PPO update with its own optimizer. `teacher`
  (a frozen actor on the `teacher` observation set) and `bc` turn on distillation: its action
  means are recorded at the student's states and the loss gains lambda(it) x ||mu_s - mu_t||^2;
  `rl_coef = 0` gives pure BC. `bc_action_dims` restricts that term to some action dims (the
  teacher's reference BC, `cwi.learning.reference_bc`, whose 'teacher' is the reference).
  """

  def __init__(
    self,
    actor: MLPModel,
    critic: MLPModel,
    storage: GroupedRolloutStorage,
    *,
    learner: CwiLearnerCfg | None = None,
    step_dt: float = 0.02,
    amp: Any = None,
    teacher: nn.Module | None = None,
    bc_action_dims: torch.Tensor | None = None,
    reward_split: Callable[[], torch.Tensor] | None = None,
    env_reward_groups: tuple[str, ...] | None = None,
    **ppo_kwargs: Any,
  ) -> None:
    super().__init__(actor, critic, storage, **ppo_kwargs)
    learner = learner if learner is not None else CwiLearnerCfg()
    self.learner = learner
    """The CWI fields of the cfg, typed (`cwi.learning.config`, where their defaults are)."""
    self.reward_groups = tuple(learner.reward_groups)
    if (STYLE_GROUP in self.reward_groups) != (amp is not None):
      raise ValueError(
        f"reward_groups {list(self.reward_groups)} and amp={type(amp).__name__}: the "
        f"'{STYLE_GROUP}' group has a reward (and a value head) exactly when there is a "
        "discriminator (cwi.learning.config.active_reward_groups)"
      )
    columns = _env_columns(self.reward_groups, env_reward_groups)
    self.env_columns = columns.to(self.device)
    """Per value-head group, its column in the env's reward split."""
    self._split_width = int(columns.max()) + 1 if len(columns) else 0
    self.single_critic = learner.single_critic
    self.num_heads = 1 if self.single_critic else len(self.reward_groups)
    weights = learner.advantage_weights or (1.0,) * self.num_heads
    if len(weights) != self.num_heads:
      raise ValueError(
        f"advantage_weights has {len(weights)} entries, expected {self.num_heads} "
        f"({'one, single critic' if self.single_critic else self.reward_groups})"
      )
    self.advantage_weights = torch.tensor(weights, dtype=torch.float, device=self.device)
    self.style_index = (
      self.reward_groups.index(STYLE_GROUP) if STYLE_GROUP in self.reward_groups else None
    )
    self.style_weight = learner.style_weight
    self.step_dt = step_dt
    self.amp = amp
    self.amp_update_steps = learner.amp.update_steps
    self.amp_batch_size = learner.amp.batch_size
    self.teacher = teacher.to(self.device).eval() if teacher is not None else None
    if self.teacher is not None:
      for p in self.teacher.parameters():
        p.requires_grad_(False)
    self.bc_action_dims = bc_action_dims
    if (teacher is None) != (learner.bc is None):
      raise ValueError("distillation needs both a teacher and a BC schedule (or neither)")
    self.bc = learner.bc
    self.rl_coef = learner.rl_coef
    self.reward_split = reward_split
    """Fallback source of the (N, G) group rewards when the env's extras lack them."""
    self.iteration = 0
    """Updates done so far: the BC schedule's argument (restored from checkpoints)."""
    self.last_group_rewards = torch.zeros(self.num_heads, device=self.device)
    storage.batch_groups = tuple(dict.fromkeys([*actor.obs_groups, *critic.obs_groups]))

  # Rollout.

  def act(self, obs: TensorDict) -> torch.Tensor:
    actions = super().act(obs)
    if not torch.isfinite(actions).all():
      raise FloatingPointError(
        "the policy produced non-finite actions (check the observations' scale and the last "
        f"losses); learning rate {self.learning_rate:.2e}"
      )
    if self.teacher is not None:
      self.transition.privileged_actions = self.teacher(obs).detach()
    return actions

  def process_env_step(
    self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor, extras: dict[str, Any]
  ) -> None:
    self.actor.update_normalization(obs)
    self.critic.update_normalization(obs)
    groups = self._group_rewards(obs, rewards, extras)
    if self.single_critic:
      groups = groups.sum(dim=-1, keepdim=True)
    if "time_outs" in extras:
      time_outs = extras["time_outs"].to(self.device)
      values = required(self.transition.values, "transition.values")
      groups = bootstrap_time_outs(groups, values, time_outs, self.gamma)
    self.last_group_rewards = groups.mean(dim=0)
    self.transition.rewards = groups
    self.transition.dones = dones
    self.storage.add_transition(self.transition)
    self.transition.clear()
    self.actor.reset(dones)
    self.critic.reset(dones)

  def _group_rewards(
    self, obs: TensorDict, rewards: torch.Tensor, extras: dict[str, Any]
  ) -> torch.Tensor:
    """(N, G) this step's rewards per group, the style column from the discriminators."""
    if "reward_groups" in extras:
      split = extras["reward_groups"].to(self.device)
    elif self.reward_split is not None:
      # A plain ManagerBasedRlEnv (mjlab's own train script): split its reward manager's step.
      split = self.reward_split().to(self.device)
    else:
      raise KeyError(
        "extras has no 'reward_groups': build the env as cwi.env.grouped.CwiRlEnv (multi-critic "
        "PPO needs the reward split over the groups)"
      )
    if split.ndim != 2 or split.shape[1] < self._split_width:
      raise ValueError(
        f"the env's reward split {tuple(split.shape)} lacks the columns of the value heads "
        f"{list(self.reward_groups)} (expected (N, {self._split_width}) or wider)"
      )
    # The heads' columns only (a copy: the env's buffer is left as it is); a group without a
    # reward (style with AMP off) has no head and its zero column is dropped here.
    groups = split.index_select(1, self.env_columns)
    if self.amp is None or self.style_index is None:
      return groups
    windows = obs[AMP_OBS].clone()
    if "amp_terminal" in extras:
      # Auto-reset envs: score the window the episode ended with, not the new episode's.
      windows[extras["amp_terminal_ids"]] = extras["amp_terminal"].to(self.device)
    # The goal in force during the transition: the flag observed before the step.
    before = required(self.transition.observations, "transition.observations")
    zero_velocity = before[AMP_COND_OBS][:, 0] > 0.5
    style = self.amp.reward(windows, zero_velocity)
    groups[:, self.style_index] = self.style_weight * style * self.step_dt
    self.amp.record(windows, zero_velocity)
    return groups

  def compute_returns(self, obs: TensorDict) -> None:
    st = self.storage
    last_values = self.critic(obs).detach()
    st.advantages, st.returns = group_gae(
      st.rewards, st.values, st.dones[..., 0], last_values, self.gamma, self.lam
    )

  # Update.

  def update(self) -> dict[str, float]:
    sums: dict[str, torch.Tensor] = {}
    bc_lambda = self.bc.value(self.iteration) if self.bc is not None else 0.0
    updates = 0
    for batch in self.storage.mini_batch_generator(self.num_mini_batches, self.num_learning_epochs):
      original = required(batch.observations, "batch.observations").batch_size[0]
      if self.symmetry is not None:
        # rsl_rl's mirror augmentation: the mini-batch gains the mirrored samples.
        self.symmetry.augment_batch(batch, original)
      self.actor(batch.observations, stochastic_output=True)
      values = self.critic(batch.observations)
      # KL, entropy and BC on the rollout's own samples (the mirrored ones have no old policy).
      params = tuple(p[:original] for p in self.actor.output_distribution_params)
      entropy = self.actor.output_entropy[:original]
      old_params = required(batch.old_distribution_params, "batch.old_distribution_params")
      self._adapt_learning_rate(old_params, params)

      # Read after the augmentation, which replaces these fields with the repeated ones.
      advantages = required(batch.advantages, "batch.advantages")
      old_values = required(batch.values, "batch.values")
      returns = required(batch.returns, "batch.returns")
      surrogate = self._surrogate_loss(batch, normalize_per_group(advantages))
      value_losses = self._value_losses(values, old_values, returns)
      value_loss = value_losses.sum()
      loss = self.rl_coef * (
        surrogate + self.value_loss_coef * value_loss - self.entropy_coef * entropy.mean()
      )
      terms = {"surrogate": surrogate, "value": value_loss, "entropy": entropy.mean()}
      for name, v in zip(self._head_names(), value_losses, strict=True):
        terms[f"value_{name}"] = v
      if self.bc is not None:
        teacher = required(batch.privileged_actions, "batch.privileged_actions")
        mean = self.actor.output_mean[:original]
        if self.bc_action_dims is not None:
          mean, teacher = mean[:, self.bc_action_dims], teacher[:, self.bc_action_dims]
        imitation = bc_loss(mean, teacher)
        loss = loss + bc_lambda * imitation
        terms["bc"] = imitation
      if self.symmetry is not None:
        loss = loss + self._symmetry_loss(batch, values, original, terms)

      if not torch.isfinite(loss):
        values = {k: float(v) for k, v in terms.items()}
        raise FloatingPointError(f"non-finite loss at update {self.iteration}: {values}")
      self.optimizer.zero_grad()
      loss.backward()
      if self.is_multi_gpu:
        self.reduce_parameters()
      self._clip_gradients()
      self.optimizer.step()
      for k, v in terms.items():
        sums[k] = sums[k] + v.detach() if k in sums else v.detach()
      updates += 1

    # One host sync for all the means (the finiteness check above is one per mini-batch).
    names = list(sums)
    means = (torch.stack([sums[k] for k in names]) / max(updates, 1)).tolist() if names else []
    out: dict[str, float] = dict(zip(names, means, strict=True))
    if self.bc is not None:
      out["bc_lambda"] = bc_lambda
    for name, r in zip(self._head_names(), self.last_group_rewards.tolist(), strict=True):
      out[f"reward_{name}"] = r
    if self.amp is not None:
      out.update(self.amp.update(self.amp_update_steps, self.amp_batch_size))
    self.storage.clear()
    self.iteration += 1
    return out

  def _symmetry_loss(
    self, batch: Any, values: torch.Tensor, original: int, terms: dict[str, torch.Tensor]
  ) -> torch.Tensor:
    """rsl_rl's mirror loss on the actor's means and, with augmentation, its critic half (the
    mirrored samples' values against the originals'), x the extension's coefficient; logged in
    `terms`, and 0 when the extension only logs (`use_mirror_loss` False)."""
    assert self.symmetry is not None
    actor_loss = self.symmetry.compute_loss(self.actor, batch, original)
    terms["symmetry"] = actor_loss
    if not self.symmetry.use_mirror_loss:
      return torch.zeros((), device=self.device)
    if self.symmetry.use_data_augmentation:
      critic_loss = (values[original:] - values[:original].detach()).pow(2).mean()
      terms["symmetry_critic"] = critic_loss
      actor_loss = actor_loss + critic_loss
    return self.symmetry.mirror_loss_coeff * actor_loss

  def _surrogate_loss(self, batch: Any, advantages: torch.Tensor) -> torch.Tensor:
    """PPO's clipped surrogate on A = sum_i w_i A_i; `advantages` (B, heads) are normalised per
    group. Called after the actor's forward pass on the mini-batch."""
    log_prob = self.actor.get_output_log_prob(batch.actions)
    ratio = torch.exp(log_prob - batch.old_actions_log_prob.squeeze(-1))
    return clipped_surrogate(
      combine_advantages(advantages, self.advantage_weights), ratio, self.clip_param
    )

  def _clip_gradients(self) -> None:
    nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
    nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)

  def _head_names(self) -> tuple[str, ...]:
    return ("sum",) if self.single_critic else self.reward_groups

  def _value_losses(
    self, values: torch.Tensor, old_values: torch.Tensor, returns: torch.Tensor
  ) -> torch.Tensor:
    """(heads,) the mean (clipped) squared value error of each head."""
    if self.use_clipped_value_loss:
      clipped = old_values + (values - old_values).clamp(-self.clip_param, self.clip_param)
      per_sample = torch.max((values - returns).pow(2), (clipped - returns).pow(2))
    else:
      per_sample = (values - returns).pow(2)
    return per_sample.mean(dim=0)

  def _adapt_learning_rate(self, old_params: tuple, new_params: tuple) -> None:
    """rsl_rl's adaptive schedule (KL between the rollout and current policy), all-reduced."""
    if self.desired_kl is None or self.schedule != "adaptive":
      return
    with torch.inference_mode():
      kl = self.actor.get_kl_divergence(old_params, new_params).mean()
      if self.is_multi_gpu:
        torch.distributed.all_reduce(kl, op=torch.distributed.ReduceOp.SUM)
        kl /= self.gpu_world_size
      if self.gpu_global_rank == 0:
        if kl > self.desired_kl * 2.0:
          self.learning_rate = max(1e-5, self.learning_rate / 1.5)
        elif 0.0 < kl < self.desired_kl / 2.0:
          self.learning_rate = min(1e-2, self.learning_rate * 1.5)
      if self.is_multi_gpu:
        lr = torch.tensor(self.learning_rate, device=self.device)
        torch.distributed.broadcast(lr, src=0)
        self.learning_rate = lr.item()
      for group in self.optimizer.param_groups:
        group["lr"] = self.learning_rate

  # Checkpoints.

  def broadcast_parameters(self) -> None:
    # rsl_rl's syncs actor and critic only; the discriminators start from rank 0's too.
    super().broadcast_parameters()
    if self.amp is not None:
      for disc in self.amp.discriminators.values():
        broadcast_module(disc)

  def save(self) -> dict:
    saved = super().save()
    saved["cwi_iteration"] = self.iteration
    saved[VALUE_HEADS_KEY] = list(self._head_names())
    if self.amp is not None:
      saved["amp_state_dict"] = self.amp.state_dict()
    return saved

  def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
    if load_cfg is None or load_cfg.get("critic"):
      self._check_value_heads(loaded_dict)
    out = super().load(loaded_dict, load_cfg, strict)
    if load_cfg is None or load_cfg.get("iteration", False):
      self.iteration = int(loaded_dict.get("cwi_iteration", 0))
    wants_amp = load_cfg is None or load_cfg.get("amp", True)
    if self.amp is not None and "amp_state_dict" in loaded_dict and wants_amp:
      self.amp.load_state_dict(loaded_dict["amp_state_dict"])
    return out

  def _check_value_heads(self, loaded_dict: dict) -> None:
    """A checkpoint's critic must have this learner's value heads; checkpoints written before
    the heads were recorded (`VALUE_HEADS_KEY`) are checked by the critic's output size."""
    heads = list(self._head_names())
    saved = loaded_dict.get(VALUE_HEADS_KEY)
    if saved is None:
      state = loaded_dict.get("critic_state_dict") or {}
      own = self._raw_critic.state_dict()
      if all(k in state and state[k].shape == v.shape for k, v in own.items()):
        return
      saved = "not recorded, of another size"
    if saved != heads:
      raise ValueError(
        f"the checkpoint's critic has value heads {saved}, this learner {heads}: resume or "
        "initialise with the checkpoint's method and AMP mode (a run without AMP from before the "
        "style head was dropped has 3 heads: its checkpoints evaluate, but do not resume)"
      )

  # Construction (rsl_rl's runner calls this with the env's first observations).

  @staticmethod
  def construct_algorithm(obs: TensorDict, env: VecEnv, cfg: dict, device: str) -> MultiCriticPPO:
    return build_multi_critic_ppo(obs, env, cfg, device, MultiCriticPPO)


def _env_columns(groups: tuple[str, ...], env_groups: tuple[str, ...] | None) -> torch.Tensor:
  """(heads,) the column of each value-head group in the env's reward split `env_groups` (None:
  the split's columns are `groups` themselves). Every env group but style must have a head:
  dropping a group that carries a reward would lose it silently."""
  if env_groups is None:
    return torch.arange(len(groups))
  env_groups = tuple(env_groups)
  missing = [g for g in groups if g not in env_groups]
  if missing:
    raise ValueError(
      f"algorithm.reward_groups {list(groups)}: {missing} not among the env's reward groups "
      f"{list(env_groups)}"
    )
  dropped = [g for g in env_groups if g not in groups and g != STYLE_GROUP]
  if dropped:
    raise ValueError(
      f"algorithm.reward_groups {list(groups)}: the env's reward groups {dropped} carry rewards "
      "but have no value head"
    )
  return torch.tensor([env_groups.index(g) for g in groups], dtype=torch.long)
