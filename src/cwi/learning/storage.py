"""rsl_rl's rollout storage with one reward / value / return / advantage column per reward group,
and, for distillation, the teacher's action means recorded at the same states."""

from __future__ import annotations

from typing import TypeVar

import torch
from rsl_rl.storage import RolloutStorage
from tensordict import TensorDict

TEACHER_ACTIONS_KEY = "_teacher_actions"

_T = TypeVar("_T")


def required(value: _T | None, name: str) -> _T:
  """`value`, one of rsl_rl's Optional transition / batch fields, which the rollout or the
  mini-batch generator fills before it is read; a RuntimeError naming the field when it is None."""
  if value is None:
    raise RuntimeError(f"{name} is None: the rollout step or mini-batch did not fill it")
  return value


class GroupedRolloutStorage(RolloutStorage):
  """`RolloutStorage("rl", ...)` whose rewards, values, returns and advantages are (T, N, G).

  rsl_rl's mini-batch generator flattens (T, N) and indexes rows, so it yields (B, G) columns
  unchanged. `teacher_actions` (T, N, A) is filled when `with_teacher_actions` is set and handed
  out per mini-batch as `batch.privileged_actions` (the field rsl_rl's distillation uses)."""

  def __init__(
    self,
    num_envs: int,
    num_transitions_per_env: int,
    obs: TensorDict,
    actions_shape: tuple[int, ...] | list[int],
    num_groups: int,
    with_teacher_actions: bool = False,
    device: str = "cpu",
  ) -> None:
    super().__init__("rl", num_envs, num_transitions_per_env, obs, actions_shape, device)
    self.num_groups = num_groups
    shape = (num_transitions_per_env, num_envs, num_groups)
    self.rewards = torch.zeros(shape, device=self.device)
    self.values = torch.zeros(shape, device=self.device)
    self.returns = torch.zeros(shape, device=self.device)
    self.advantages = torch.zeros(shape, device=self.device)
    self.batch_groups: tuple[str, ...] | None = None
    """The observation groups mini-batches carry (gathering the AMP and teacher groups the PPO
    update never reads costs a few % of it); None: all."""
    self.teacher_actions = (
      torch.zeros(num_transitions_per_env, num_envs, *actions_shape, device=self.device)
      if with_teacher_actions
      else None
    )

  def add_transition(self, transition: RolloutStorage.Transition) -> None:
    # rsl_rl's version views rewards as (N, 1); here they are (N, G). Otherwise the same
    # bookkeeping as RolloutStorage.add_transition (feed-forward RL).
    step = self.step
    if step >= self.num_transitions_per_env:
      raise OverflowError("rollout storage is full; call clear() before adding transitions")
    rewards = required(transition.rewards, "transition.rewards")
    if rewards.shape != (self.num_envs, self.num_groups):
      raise ValueError(
        f"grouped rewards must be ({self.num_envs}, {self.num_groups}), got {tuple(rewards.shape)}"
      )
    self.observations[step].copy_(required(transition.observations, "transition.observations"))
    self.actions[step].copy_(required(transition.actions, "transition.actions"))
    self.rewards[step].copy_(rewards)
    self.dones[step].copy_(required(transition.dones, "transition.dones").view(-1, 1))
    self.values[step].copy_(required(transition.values, "transition.values"))
    log_prob = required(transition.actions_log_prob, "transition.actions_log_prob")
    self.actions_log_prob[step].copy_(log_prob.view(-1, 1))
    params = required(transition.distribution_params, "transition.distribution_params")
    stored = self.distribution_params
    if stored is None:
      stored = self.distribution_params = tuple(
        torch.zeros(self.num_transitions_per_env, *p.shape, device=self.device) for p in params
      )
    for i, p in enumerate(params):
      stored[i][step].copy_(p)
    if self.teacher_actions is not None:
      teacher = required(transition.privileged_actions, "transition.privileged_actions")
      self.teacher_actions[step].copy_(teacher)
    self._save_hidden_states(transition.hidden_states)
    self.step += 1

  def mini_batch_generator(self, num_mini_batches: int, num_epochs: int = 8):
    """rsl_rl's generator over only the observation groups the update reads (`batch_groups`,
    set by the algorithm; all when None), plus the teacher's action means of the same rows."""
    full = self.observations
    keys = list(full.keys()) if self.batch_groups is None else list(self.batch_groups)
    view = full.select(*keys)
    # rsl_rl's generator draws its own permutation of the rows, so the teacher actions travel
    # inside the observations for the duration of the generator.
    if self.teacher_actions is not None:
      view[TEACHER_ACTIONS_KEY] = self.teacher_actions
    self.observations = view
    try:
      for batch in super().mini_batch_generator(num_mini_batches, num_epochs):
        if self.teacher_actions is not None:
          observations = required(batch.observations, "batch.observations")
          batch.privileged_actions = observations[TEACHER_ACTIONS_KEY]
        yield batch
    finally:
      self.observations = full
