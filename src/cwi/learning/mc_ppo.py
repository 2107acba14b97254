"""Multi-critic PPO with the AMP style reward and, for the student, annealed action-matching BC
(paper Sec. III-C and III-D), as an rsl_rl algorithm class: mjlab's runner builds it from
`class_name = "cwi.learning.mc_ppo:MultiCriticPPO"` (no fork of rsl_rl).

Per env step the env reports the reward split over the groups (`extras["reward_groups"]`, loco /
upper / style, already x step_dt); the style column is filled here from the active discriminator,
as `style_weight x r_style x step_dt` (the env's dt convention, docs/env.md D7). One critic head
per group, group-wise GAE with per-group time-out bootstrapping, per-group advantage normalisation
in each mini-batch, A = sum_i w_i A_i in the clipped surrogate, one (clipped) value loss per head.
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

from cwi.env.rewards import REWARD_GROUPS
from cwi.learning.advantages import (
  bootstrap_time_outs,
  combine_advantages,
  group_gae,
  normalize_per_group,
)
from cwi.learning.bc import BcSchedule, bc_loss
from cwi.learning.storage import GroupedRolloutStorage

AMP_OBS = "amp"
AMP_COND_OBS = "amp_cond"
TEACHER_OBS_SET = "teacher"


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
  `rl_coef = 0` gives pure BC.
  """

  def __init__(
    self,
    actor: MLPModel,
    critic: MLPModel,
    storage: GroupedRolloutStorage,
    *,
    reward_groups: tuple[str, ...] = REWARD_GROUPS,
    advantage_weights: tuple[float, ...] | None = None,
    single_critic: bool = False,
    style_weight: float = 2.0,
    step_dt: float = 0.02,
    amp: Any = None,
    amp_update_steps: int = 2,
    amp_batch_size: int = 4096,
    teacher: MLPModel | None = None,
    bc: BcSchedule | None = None,
    rl_coef: float = 1.0,
    reward_split: Callable[[], torch.Tensor] | None = None,
    **ppo_kwargs: Any,
  ) -> None:
    super().__init__(actor, critic, storage, **ppo_kwargs)
    self.reward_groups = tuple(reward_groups)
    self.single_critic = single_critic
    self.num_heads = 1 if single_critic else len(self.reward_groups)
    weights = advantage_weights or (1.0,) * self.num_heads
    if len(weights) != self.num_heads:
      raise ValueError(
        f"advantage_weights has {len(weights)} entries, expected {self.num_heads} "
        f"({'one, single critic' if single_critic else self.reward_groups})"
      )
    self.advantage_weights = torch.tensor(weights, dtype=torch.float, device=self.device)
    self.style_index = self.reward_groups.index("style") if "style" in self.reward_groups else None
    self.style_weight = style_weight
    self.step_dt = step_dt
    self.amp = amp
    self.amp_update_steps = amp_update_steps
    self.amp_batch_size = amp_batch_size
    self.teacher = teacher.to(self.device).eval() if teacher is not None else None
    if self.teacher is not None:
      for p in self.teacher.parameters():
        p.requires_grad_(False)
    if (teacher is None) != (bc is None):
      raise ValueError("distillation needs both a teacher and a BC schedule (or neither)")
    self.bc = bc
    self.rl_coef = rl_coef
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
      groups = bootstrap_time_outs(groups, self.transition.values, time_outs, self.gamma)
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
      groups = extras["reward_groups"].to(self.device).clone()
    elif self.reward_split is not None:
      # A plain ManagerBasedRlEnv (mjlab's own train script): split its reward manager's step.
      groups = self.reward_split().to(self.device)
    else:
      raise KeyError(
        "extras has no 'reward_groups': build the env as cwi.env.grouped.CwiRlEnv (multi-critic "
        "PPO needs the reward split over the groups)"
      )
    if self.amp is None or self.style_index is None:
      return groups
    windows = obs[AMP_OBS].clone()
    if "amp_terminal" in extras:
      # Auto-reset envs: score the window the episode ended with, not the new episode's.
      windows[extras["amp_terminal_ids"]] = extras["amp_terminal"].to(self.device)
    # The goal in force during the transition: the flag observed before the step.
    zero_velocity = self.transition.observations[AMP_COND_OBS][:, 0] > 0.5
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
      original = batch.observations.batch_size[0]
      if self.symmetry is not None:
        # rsl_rl's mirror augmentation: the mini-batch gains the mirrored samples.
        self.symmetry.augment_batch(batch, original)
      self.actor(batch.observations, stochastic_output=True)
      values = self.critic(batch.observations)
      # KL, entropy and BC on the rollout's own samples (the mirrored ones have no old policy).
      params = tuple(p[:original] for p in self.actor.output_distribution_params)
      entropy = self.actor.output_entropy[:original]
      self._adapt_learning_rate(batch.old_distribution_params, params)

      surrogate = self._surrogate_loss(batch, normalize_per_group(batch.advantages))
      value_losses = self._value_losses(values, batch.values, batch.returns)
      value_loss = value_losses.sum()
      loss = self.rl_coef * (
        surrogate + self.value_loss_coef * value_loss - self.entropy_coef * entropy.mean()
      )
      terms = {"surrogate": surrogate, "value": value_loss, "entropy": entropy.mean()}
      for name, v in zip(self._head_names(), value_losses, strict=True):
        terms[f"value_{name}"] = v
      if self.bc is not None:
        imitation = bc_loss(self.actor.output_mean[:original], batch.privileged_actions)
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

  def save(self) -> dict:
    saved = super().save()
    saved["cwi_iteration"] = self.iteration
    if self.amp is not None:
      saved["amp_state_dict"] = self.amp.state_dict()
    return saved

  def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
    out = super().load(loaded_dict, load_cfg, strict)
    if load_cfg is None or load_cfg.get("iteration", False):
      self.iteration = int(loaded_dict.get("cwi_iteration", 0))
    wants_amp = load_cfg is None or load_cfg.get("amp", True)
    if self.amp is not None and "amp_state_dict" in loaded_dict and wants_amp:
      self.amp.load_state_dict(loaded_dict["amp_state_dict"])
    return out

  # Construction (rsl_rl's runner calls this with the env's first observations).

  @staticmethod
  def construct_algorithm(obs: TensorDict, env: VecEnv, cfg: dict, device: str) -> MultiCriticPPO:
    from cwi.learning.build import build_multi_critic_ppo

    return build_multi_critic_ppo(obs, env, cfg, device)
