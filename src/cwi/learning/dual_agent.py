"""Two PPO agents in one env (FALCON*): a lower-body and an upper-body policy trained jointly.

Each agent is its own actor MLP over the same input (FALCON*: the full proprioceptive state and
both goals) producing its own slice of the action vector, and its own privileged critic MLP giving
the value heads of the reward groups it is trained on: the lower agent on locomotion (+ style when
AMP is on), the upper agent on upper-body tracking (the head joints belong to the upper agent, as
their tracking reward is in the upper group). Each agent's clipped surrogate uses its own policy
ratio (the log-probability of its action slice) and its own advantage (its groups normalised per
group, then summed); each has its own learning rate, adapted from its own KL, and its own gradient
clipping. The two actors are one rsl_rl model with a block-structured MLP (`SplitMLPModel`), so
rollouts, storage, checkpoints and ONNX export are rsl_rl's and CWI's unchanged: the exported
graph is the joint policy a robot runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn as nn
from rsl_rl.models import MLPModel
from rsl_rl.modules import MLP
from tensordict import TensorDict
from torch.distributions import Normal, kl_divergence

from cwi.learning.advantages import combine_advantages
from cwi.learning.build import build_multi_critic_ppo, value_head_groups
from cwi.learning.mc_ppo import MultiCriticPPO, clipped_surrogate


class SplitMLP(nn.Module):
  """One MLP per part, all on the same input; part i writes the output indices `parts[i]`."""

  inverse: torch.Tensor
  """The buffer that restores the output order from cat(parts)."""

  def __init__(
    self,
    input_dim: int,
    parts: Sequence[Sequence[int]],
    hidden_dims: Sequence[int],
    activation: str,
  ) -> None:
    super().__init__()
    order = [i for part in parts for i in part]
    if sorted(order) != list(range(len(order))):
      raise ValueError(f"parts {parts} must cover 0..{len(order) - 1} exactly once")
    self.parts = nn.ModuleList(MLP(input_dim, len(p), list(hidden_dims), activation) for p in parts)
    # cat(parts) holds output order[k] at position k; gathering with the inverse restores order.
    inverse = torch.empty(len(order), dtype=torch.long)
    inverse[torch.tensor(order)] = torch.arange(len(order))
    self.register_buffer("inverse", inverse, persistent=False)
    self.part_indices = [list(p) for p in parts]

  def forward(self, x: torch.Tensor) -> torch.Tensor:
    return torch.cat([mlp(x) for mlp in self.parts], dim=-1).index_select(-1, self.inverse)


class SplitMLPModel(MLPModel):
  """rsl_rl's MLPModel whose MLP is a `SplitMLP`: `parts` lists, per agent, the output indices it
  produces (actions for an actor, value heads for a critic)."""

  def __init__(
    self,
    obs: TensorDict,
    obs_groups: dict[str, list[str]],
    obs_set: str,
    output_dim: int,
    parts: Sequence[Sequence[int]] = (),
    hidden_dims: Sequence[int] = (256, 256, 256),
    activation: str = "elu",
    obs_normalization: bool = False,
    distribution_cfg: dict | None = None,
  ) -> None:
    super().__init__(
      obs, obs_groups, obs_set, output_dim, list(hidden_dims), activation, obs_normalization,
      distribution_cfg,
    )  # fmt: skip
    if sum(len(p) for p in parts) != output_dim:
      raise ValueError(f"parts {parts} do not cover the {output_dim} outputs")
    self.mlp = SplitMLP(self._get_latent_dim(), parts, hidden_dims, activation)
    if self.distribution is not None:
      self.distribution.init_mlp_weights(self.mlp)


@dataclass(frozen=True)
class Agent:
  name: str
  actions: tuple[int, ...]
  """Indices of its action slice."""
  heads: tuple[int, ...]
  """Indices of the critic heads (reward groups) its advantage is made of."""


def agents_for(
  num_lower_actions: int, num_actions: int, reward_groups: tuple[str, ...]
) -> tuple[Agent, Agent]:
  """FALCON*'s two agents over CWI's action order (lower joints first) and reward groups."""
  lower_heads = tuple(i for i, g in enumerate(reward_groups) if g in ("loco", "style"))
  upper_heads = tuple(i for i, g in enumerate(reward_groups) if g == "upper")
  if not lower_heads or not upper_heads:
    raise ValueError(f"reward groups {reward_groups} lack 'loco' or 'upper'")
  return (
    Agent("lower", tuple(range(num_lower_actions)), lower_heads),
    Agent("upper", tuple(range(num_lower_actions, num_actions)), upper_heads),
  )


class DualAgentPPO(MultiCriticPPO):
  """Multi-critic PPO split into independent agents (see the module docstring). The actor and the
  critic must be `SplitMLPModel`s whose parts are, in order, the agents' action slices and value
  heads; the Gaussian's std is one parameter vector, each entry updated by its agent's loss."""

  def __init__(self, *args: Any, agents: Sequence[Agent], **kwargs: Any) -> None:
    super().__init__(*args, **kwargs)
    if self.single_critic:
      raise ValueError("dual-agent PPO needs one critic head per reward group")
    self.agents = tuple(agents)
    actor_mlp, critic_mlp = self.actor.mlp, self.critic.mlp
    if not isinstance(actor_mlp, SplitMLP) or not isinstance(critic_mlp, SplitMLP):
      raise TypeError("dual-agent PPO needs SplitMLPModel actor and critic")
    for k, agent in enumerate(self.agents):
      if list(agent.actions) != actor_mlp.part_indices[k]:
        raise ValueError(f"agent {agent.name}: actor part {k} is not its action slice")
      if list(agent.heads) != critic_mlp.part_indices[k]:
        raise ValueError(f"agent {agent.name}: critic part {k} is not its value heads")
    # One param group per agent (its actor and critic MLPs) so each gets its own adaptive rate;
    # the shared std vector follows the slower of the two.
    self.agent_params = [
      [*actor_mlp.parts[k].parameters(), *critic_mlp.parts[k].parameters()]
      for k in range(len(self.agents))
    ]
    owned = {id(p) for params in self.agent_params for p in params}
    shared = [
      p for p in [*self.actor.parameters(), *self.critic.parameters()] if id(p) not in owned
    ]
    groups = [{"params": params, "lr": self.learning_rate} for params in self.agent_params]
    groups.append({"params": shared, "lr": self.learning_rate})
    self.optimizer = type(self.optimizer)(groups, lr=self.learning_rate)
    self.agent_learning_rates = [self.learning_rate] * len(self.agents)

  def _surrogate_loss(self, batch: Any, advantages: torch.Tensor) -> torch.Tensor:
    new = Normal(self.actor.output_mean, self.actor.output_std).log_prob(batch.actions)
    old_mean, old_std = batch.old_distribution_params
    old = Normal(old_mean, old_std).log_prob(batch.actions)
    loss = advantages.new_zeros(())
    for agent in self.agents:
      a, h = list(agent.actions), list(agent.heads)
      ratio = torch.exp(new[:, a].sum(-1) - old[:, a].sum(-1))
      adv = combine_advantages(advantages[:, h], self.advantage_weights[h])
      loss = loss + clipped_surrogate(adv, ratio, self.clip_param)
    return loss

  def _clip_gradients(self) -> None:
    for params in self.agent_params:
      nn.utils.clip_grad_norm_(params, self.max_grad_norm)
    nn.utils.clip_grad_norm_(self.optimizer.param_groups[-1]["params"], self.max_grad_norm)

  def _adapt_learning_rate(self, old_params: tuple, new_params: tuple) -> None:
    """rsl_rl's adaptive rule, per agent, on the KL of the agent's own action slice."""
    if self.desired_kl is None or self.schedule != "adaptive":
      return
    with torch.inference_mode():
      per_dim = kl_divergence(Normal(*old_params), Normal(*new_params))
      kls = torch.stack([per_dim[:, list(a.actions)].sum(-1).mean() for a in self.agents])
      if self.is_multi_gpu:
        torch.distributed.all_reduce(kls, op=torch.distributed.ReduceOp.SUM)
        kls /= self.gpu_world_size
      rates = self.agent_learning_rates
      if self.gpu_global_rank == 0:
        for k, kl in enumerate(kls.tolist()):
          if kl > self.desired_kl * 2.0:
            rates[k] = max(1e-5, rates[k] / 1.5)
          elif 0.0 < kl < self.desired_kl / 2.0:
            rates[k] = min(1e-2, rates[k] * 1.5)
      if self.is_multi_gpu:
        synced = torch.tensor(rates, device=self.device)
        torch.distributed.broadcast(synced, src=0)
        rates[:] = synced.tolist()
      for group, lr in zip(self.optimizer.param_groups, [*rates, min(rates)], strict=True):
        group["lr"] = lr
      self.learning_rate = min(rates)

  def update(self) -> dict[str, float]:
    out = super().update()
    for agent, lr in zip(self.agents, self.agent_learning_rates, strict=True):
      out[f"learning_rate_{agent.name}"] = lr
    return out

  def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
    out = super().load(loaded_dict, load_cfg, strict)
    self.agent_learning_rates = [g["lr"] for g in self.optimizer.param_groups[:-1]]
    return out

  @staticmethod
  def construct_algorithm(obs: TensorDict, env: Any, cfg: dict, device: str) -> DualAgentPPO:
    return build_dual_agent_ppo(obs, env, cfg, device)


def build_dual_agent_ppo(obs: TensorDict, env: Any, cfg: dict, device: str) -> DualAgentPPO:
  """FALCON*'s learner (`cwi.learning.dual_agent`): the runner cfg's actor and critic become
  split models, one part per agent, so the run's checkpoints carry the split and `load_actor`
  rebuilds it. The lower agent's actions are the robot's lower joints (first in CWI's action
  order); `algorithm.num_lower_actions` sets their number for an env without a CWI robot."""
  from cwi.env.commands import UPPER_COMMAND
  from cwi.robots import get_robot

  num_lower = cfg["algorithm"].pop("num_lower_actions", None)
  if num_lower is None:
    num_lower = len(get_robot(env.unwrapped.cfg.commands[UPPER_COMMAND].robot).lower_joints)
  # The lower agent's heads are loco + style, or loco alone without AMP (FALCON* has none).
  groups = value_head_groups(cfg)
  agents = agents_for(num_lower, env.num_actions, groups)
  split_model = f"{SplitMLPModel.__module__}:{SplitMLPModel.__name__}"
  for key, parts in (("actor", [a.actions for a in agents]), ("critic", [a.heads for a in agents])):
    cfg[key] = {**cfg[key], "class_name": split_model, "parts": [list(p) for p in parts]}
  return build_multi_critic_ppo(obs, env, cfg, device, DualAgentPPO, agents=agents)
