"""Reference BC for the teacher: a BC term that pulls the upper-body action means toward the
actions whose joint targets are the reference's own joint angles q_u^ref (the CPU recipe's
curriculum, not the paper's method; docs/cpu_recipe.md section 7).

Why: on the CPU budget PPO alone did not move the upper tracking errors in 1.4 M env-steps (K_u
0.26 m, hands 0.46 m, the zero-action levels 0.32 / 0.55 m), while commanding the upper joints to
q_u^ref through the same PD actuators gives 0.037 / 0.064 m. The retargeted q_u^ref is a
demonstration of the upper body's action; regressing on it, annealed away by stages, hands PPO a
policy that already tracks. The teacher's interface is unchanged (it still sees m_u and outputs
joint targets), so its student distils it as before.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

if TYPE_CHECKING:
  from mjlab.envs import ManagerBasedRlEnv
  from tensordict import TensorDict

ACTION_TERM = "joint_pos"
"""The env's joint-position action term (every CWI task's only one)."""


class ReferenceUpperActions(nn.Module):
  """The actions (N, A) whose upper joints' targets are q_u^ref at the env's current reference
  frame: (q_u^ref - offset) / scale on the upper action dims (`dims`), 0 on the others (the BC
  term reads only `dims`). Called where the policy acts, so the frame is the observation's."""

  def __init__(self, env: ManagerBasedRlEnv) -> None:
    super().__init__()
    from mjlab.envs.mdp.actions.actions import JointPositionAction

    from cwi.env.mdp.quantities import upper_reference
    from cwi.robots import get_robot

    self._env = env
    self._upper_reference = upper_reference
    upper_joints = get_robot(upper_reference(env).cfg.robot).upper_joints
    term = env.action_manager.get_term(ACTION_TERM)
    if not isinstance(term, JointPositionAction):
      raise TypeError(
        f"reference BC needs '{ACTION_TERM}' to be a joint-position action, got "
        f"{type(term).__name__}"
      )
    names = list(term.target_names)
    missing = [j for j in upper_joints if j not in names]
    if missing:
      raise ValueError(f"action term '{ACTION_TERM}' has no upper joints {missing}")
    if env.action_manager.total_action_dim != len(names):
      raise ValueError(
        f"reference BC needs '{ACTION_TERM}' to be the env's only action term "
        f"({env.action_manager.total_action_dim} actions, the term has {len(names)})"
      )
    self.dims = torch.tensor([names.index(j) for j in upper_joints], device=env.device)
    self._term = term

  def forward(self, obs: TensorDict) -> torch.Tensor:
    del obs  # The target is the env's reference itself, not a function of the observation.
    q_ref = self._upper_reference(self._env).ref["joint_pos"]
    scale, offset = self._term.scale, self._term.offset
    actions = torch.zeros(
      q_ref.shape[0], self._env.action_manager.total_action_dim, device=q_ref.device
    )
    actions[:, self.dims] = (q_ref - _at(offset, self.dims)) / _at(scale, self.dims)
    return actions


def _at(value: torch.Tensor | float, dims: torch.Tensor) -> torch.Tensor | float:
  return value[:, dims] if isinstance(value, torch.Tensor) else value
