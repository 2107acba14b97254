"""The teacher's reference BC target (`cwi.learning.reference_bc`): the actions whose upper joint
targets are the reference's q_u^ref, through the env's own action term."""

from __future__ import annotations

import torch

from cwi.env.mdp.quantities import upper_reference
from cwi.learning.reference_bc import ACTION_TERM, ReferenceUpperActions
from cwi.robots import get_robot


def test_reference_actions_command_the_reference_joint_angles(oli_teacher_env) -> None:
  env = oli_teacher_env
  reference = ReferenceUpperActions(env)
  term = env.action_manager.get_term(ACTION_TERM)
  spec = get_robot("oli")
  assert reference.dims.tolist() == list(
    range(len(spec.lower_joints), len(spec.lower_joints) + len(spec.upper_joints))
  )
  actions = reference(None)
  assert actions.shape == (env.num_envs, env.action_manager.total_action_dim)
  others = torch.ones(actions.shape[1], dtype=torch.bool)
  others[reference.dims] = False
  assert (actions[:, others] == 0).all()
  # The joint targets the action term makes of them (raw x scale + offset) are q_u^ref.
  saved = term.raw_action.clone()
  term.process_actions(actions)
  q_ref = upper_reference(env).ref["joint_pos"]
  processed = term._processed_actions  # mjlab keeps the targets it applies here (no property)
  torch.testing.assert_close(processed[:, reference.dims], q_ref)
  term.process_actions(saved)


def test_the_reference_actions_track_the_reference(oli_teacher_env) -> None:
  # What makes them a demonstration: commanded (legs at their nominal targets) they keep the
  # upper joints near q_u^ref (measured 0.06 rad at 16 envs x 200 steps), the zero action not.
  env = oli_teacher_env
  reference = ReferenceUpperActions(env)
  term = env.action_manager.get_term(ACTION_TERM)
  upper_ids = term.target_ids[reference.dims]
  env.reset()
  errors = []
  for policy in ("reference", "zero"):
    error = 0.0
    for _ in range(30):
      actions = reference(None) if policy == "reference" else torch.zeros_like(reference(None))
      env.step(actions)
      q = env.scene["robot"].data.joint_pos[:, upper_ids]
      error += float((q - upper_reference(env).ref["joint_pos"]).abs().mean())
    errors.append(error / 30)
  assert errors[0] < 0.15 and errors[0] < 0.5 * errors[1], errors
